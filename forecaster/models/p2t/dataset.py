"""Agent-centred, heading-aligned scene crops and grid targets, batched and cached.

One :class:`GridData` holds, per trajectory window, a ``uint8 [6, S, S]`` crop (B, G, R,
walkable fraction x255, Y-Net label 0-5 (0 = outside the image / no mask), inside-image
x255) rotated so the agent's heading points along +col, the history and future in the
agent frame (cell units), the goal cell (last future point clipped to the grid) and the
expert cell path (future discretised until it first leaves the grid). Built scene by scene
with one ``cv2.warpAffine`` per channel group from a pre-downscaled image, and cached as an
``.npz`` under ``$LOOPCAST_CACHE`` (default ``~/.cache/loopcast/p2t``), never in the repo.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, fields
from pathlib import Path

import cv2
import numpy as np

from forecaster.constants import HORIZON_STEPS
from forecaster.models.p2t.grid import (
    GridSpec, clip_to_grid, expert_path, fill_history, heading_from_history, local_to_cell, world_to_local,
)

CACHE_VERSION = 2
MAX_PATH = 64
CHANNELS = ("b", "g", "r", "walkable", "ynet", "inside")


def cache_dir() -> Path:
    from forecaster.data.root import cache_root

    d = cache_root() / "p2t"
    d.mkdir(parents=True, exist_ok=True)
    return d


@dataclass
class GridData:
    """Grid inputs and targets of N agents (arrays are numpy, first axis N).

    Attributes:
        crops: uint8 [N, 6, S, S] (channels in ``CHANNELS``), S = grid.crop_size.
        hist: float32 [N, 8, 2] history in the agent frame, cell units (newest = origin).
        fut: float32 [N, 12, 2] future in the agent frame, cell units (zeros when unknown).
        origin_px: float64 [N, 2] newest observed position (pixels); heading: float64 [N] rad.
        cell_px: float64 [N] cell side in pixels; meters_per_pixel: float64 [N].
        goal: int64 [N] flat goal cell (last future point clipped to the grid), -1 when unknown.
        paths: int64 [N, MAX_PATH] expert flat-cell path from the centre, -1 padded.
        left_grid: bool [N] the future leaves the grid (path cut at its exit).
        scene_id: str [N]; meta_id: int64 [N].
    """

    crops: np.ndarray
    hist: np.ndarray
    fut: np.ndarray
    origin_px: np.ndarray
    heading: np.ndarray
    cell_px: np.ndarray
    meters_per_pixel: np.ndarray
    goal: np.ndarray
    paths: np.ndarray
    left_grid: np.ndarray
    scene_id: np.ndarray
    meta_id: np.ndarray

    def __len__(self) -> int:
        return int(self.goal.shape[0])

    def select(self, idx) -> "GridData":
        return GridData(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @property
    def path_len(self) -> np.ndarray:
        return (self.paths >= 0).sum(1)

    def save(self, path: Path) -> None:
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **{f.name: getattr(self, f.name) for f in fields(self)})
        os.replace(tmp, path)

    @staticmethod
    def load(path: Path) -> "GridData":
        with np.load(path, allow_pickle=False) as z:
            return GridData(**{f.name: z[f.name] for f in fields(GridData)})


def _crop_affine(origin_px: np.ndarray, heading: float, px_per_crop: float, crop_size: int) -> np.ndarray:
    """2x3 map from crop pixel (u, v) to the downscaled-image pixel (for WARP_INVERSE_MAP).

    Crop pixel (u, v) has local (x, y) = ((u + 0.5) * ppc - E, (v + 0.5) * ppc - E), E = half extent;
    world = origin + R(heading) (x, y); downscaled pixel = (world + 0.5) / ppc - 0.5.
    """
    c, s = np.cos(heading), np.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    off = 0.5 - crop_size / 2.0
    t = rot @ np.array([off, off]) + (origin_px + 0.5) / px_per_crop - 0.5
    return np.hstack([rot, t[:, None]])


@dataclass(frozen=True)
class SceneRasters:
    """A scene's rasters downscaled to crop resolution (one scale per scene)."""

    image: np.ndarray        # uint8 [h, w, 3]
    aux: np.ndarray          # float32 [h, w, 2]: walkable fraction, inside
    ynet: np.ndarray         # uint8 [h, w]
    px_per_crop: float


def scene_rasters(image: np.ndarray, walkable: np.ndarray | None, ynet: np.ndarray | None, px_per_crop: float) -> SceneRasters:
    h, w = image.shape[:2]
    size = (max(1, int(round(w / px_per_crop))), max(1, int(round(h / px_per_crop))))
    img = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    walk = np.ones((h, w), np.float32) if walkable is None else walkable.astype(np.float32)
    aux = np.stack([cv2.resize(walk, size, interpolation=cv2.INTER_AREA), np.ones(size[::-1], np.float32)], axis=-1)
    yn = np.zeros((h, w), np.uint8) if ynet is None else ynet.astype(np.uint8)
    yn = cv2.resize(yn, size, interpolation=cv2.INTER_NEAREST)
    return SceneRasters(img, aux, yn, px_per_crop)


def extract_crops(rasters: SceneRasters, origin_px: np.ndarray, heading: np.ndarray, crop_size: int) -> np.ndarray:
    """uint8 [N, 6, S, S] heading-aligned crops centred on each origin."""
    out = np.zeros((len(origin_px), 6, crop_size, crop_size), np.uint8)
    flags = cv2.WARP_INVERSE_MAP
    dsize = (crop_size, crop_size)
    for i in range(len(origin_px)):
        m = _crop_affine(origin_px[i], float(heading[i]), rasters.px_per_crop, crop_size)
        img = cv2.warpAffine(rasters.image, m, dsize, flags=cv2.INTER_LINEAR | flags, borderValue=0)
        aux = cv2.warpAffine(rasters.aux, m, dsize, flags=cv2.INTER_LINEAR | flags, borderValue=0)
        yn = cv2.warpAffine(rasters.ynet, m, dsize, flags=cv2.INTER_NEAREST | flags, borderValue=0)
        out[i, :3] = img.transpose(2, 0, 1)
        out[i, 3] = np.clip(aux[..., 0] * 255 + 0.5, 0, 255).astype(np.uint8)
        out[i, 4] = yn
        out[i, 5] = np.clip(aux[..., 1] * 255 + 0.5, 0, 255).astype(np.uint8)
    return out


def agent_frames(history_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(filled history, origin [N,2], heading [N]) from pixel histories [N, 8, 2] (NaN allowed)."""
    h = fill_history(history_px)
    return h, h[:, -1].copy(), heading_from_history(h)


def targets(fut_cells: np.ndarray, grid: GridSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(goal [N], paths [N, MAX_PATH], left_grid [N]) from futures in the agent frame (cell units)."""
    n = len(fut_cells)
    row, col = local_to_cell(fut_cells[:, -1], grid.size, 1.0)
    goal = clip_to_grid(row, col, grid.size)
    paths = np.full((n, MAX_PATH), -1, np.int64)
    left = np.zeros(n, bool)
    for i in range(n):
        p, left[i] = expert_path(fut_cells[i], grid.size, 1.0)
        p = p[:MAX_PATH]
        paths[i, :len(p)] = p
    return goal, paths, left


def build_grid_data(history_px: np.ndarray, future_px: np.ndarray | None, meters_per_pixel: np.ndarray,
                    scene_id: np.ndarray, meta_id: np.ndarray, scenes: dict[str, tuple], grid: GridSpec) -> GridData:
    """GridData from pixel tracks; ``scenes`` maps scene id -> (image, walkable, ynet)."""
    n = len(history_px)
    h, origin, heading = agent_frames(history_px)
    cell = grid.cell_size_px(meters_per_pixel)
    hist = world_to_local(h, origin, heading) / cell[:, None, None]
    if future_px is not None:
        fut = world_to_local(future_px, origin, heading) / cell[:, None, None]
        goal, paths, left = targets(fut, grid)
    else:
        fut = np.zeros((n, 12, 2))
        goal, paths, left = np.full(n, -1, np.int64), np.full((n, MAX_PATH), -1, np.int64), np.zeros(n, bool)
    crops = np.zeros((n, 6, grid.crop_size, grid.crop_size), np.uint8)
    for sc in sorted(set(scene_id.tolist())):
        idx = np.nonzero(scene_id == sc)[0]
        image, walkable, ynet = scenes[sc]
        cells = np.unique(cell[idx])
        for c in cells:  # one scale per scene in practice
            sub = idx[cell[idx] == c]
            rasters = scene_rasters(image, walkable, ynet, float(c) / grid.crop_per_cell)
            crops[sub] = extract_crops(rasters, origin[sub], heading[sub], grid.crop_size)
    return GridData(crops, hist.astype(np.float32), fut.astype(np.float32), origin, heading, cell,
                    np.asarray(meters_per_pixel, float), goal, paths, left, np.asarray(scene_id).astype(str),
                    np.asarray(meta_id, np.int64))


def samples_grid_data(samples, grid: GridSpec, root: Path) -> GridData:
    """GridData of TrajNet-format samples (crops cut from each scene's assets under ``root``)."""
    from forecaster.data import load_scene_assets

    scenes = {}
    for sc in samples.scenes:
        a = load_scene_assets(sc, root)
        scenes[sc] = (a.image, a.walkable, a.ynet_mask)
    return build_grid_data(samples.history_px, samples.future_px, samples.meters_per_pixel, samples.scene_id,
                           samples.meta_id, scenes, grid)


def load_grid_data(split: str, grid: GridSpec, data=None, verbose: bool = True) -> GridData:
    """GridData of a TrajNet split (``train``, ``val``, ``test``), cached on disk."""
    from forecaster.data import load_split
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    key = hashlib.sha1(f"{CACHE_VERSION}|{root}|{split}|{grid.tag()}".encode()).hexdigest()[:10]
    path = cache_dir() / f"{split}_{grid.tag()}_{key}.npz"
    if path.is_file():
        return GridData.load(path)
    gd = samples_grid_data(load_split(split, root), grid, root)
    gd.save(path)
    if verbose:
        print(f"p2t: cached {len(gd)} {split} agents ({grid.tag()}) at {path}")
    return gd



def grid_data_from_context(history_m: np.ndarray, scene, grid: GridSpec) -> GridData:
    """GridData (no targets) for the forecaster API: histories [N, 8, 2] in metres + a SceneContext.

    This is how part 2 (the trajectory generator) feeds the planner in closed loop.
    """
    mpp = float(scene.meters_per_pixel)
    hist_px = np.asarray(history_m, dtype=float) / mpp
    image = scene.image if scene.image is not None else np.zeros((1, 1, 3), np.uint8)
    n = len(hist_px)
    return build_grid_data(hist_px, None, np.full(n, mpp), np.array([scene.scene_id] * n), np.arange(n),
                           {scene.scene_id: (image, scene.walkable, scene.semantic)}, grid)


NEUTRAL_METERS_PER_PIXEL = 0.037  # typical SDD scale, used only when no scene is given
NEUTRAL_GREY = 128


def neutral_grid_data(history_px: np.ndarray, meters_per_pixel: float, grid, cell_scale: np.ndarray | None = None) -> GridData:
    """GridData of agents without a scene: every crop is uniform grey, all walkable, no labels, inside.
    ``cell_scale`` [N]: each agent's grid cell is this many times the grid's (None: 1)."""
    n = len(history_px)
    h, origin, heading = agent_frames(history_px)
    cell = grid.cell_size_px(np.full(n, meters_per_pixel)) * (1.0 if cell_scale is None else np.asarray(cell_scale, float))
    hist = world_to_local(h, origin, heading) / cell[:, None, None]
    crops = np.zeros((n, len(CHANNELS), grid.crop_size, grid.crop_size), np.uint8)
    crops[:, :3] = NEUTRAL_GREY
    crops[:, CHANNELS.index("walkable")] = 255
    crops[:, CHANNELS.index("inside")] = 255
    return GridData(crops, hist.astype(np.float32), np.zeros((n, HORIZON_STEPS, 2), np.float32), origin, heading, cell,
                    np.full(n, meters_per_pixel), np.full(n, -1, np.int64), np.full((n, MAX_PATH), -1, np.int64),
                    np.zeros(n, bool), np.array(["none"] * n), np.arange(n, dtype=np.int64))
