"""``Scene``: the static world of an episode — image, metres per pixel, walkable mask, obstacles.

World frame (DESIGN.md): metres, ``world = pixel * meters_per_pixel``, x along image
columns, y along image rows, origin at the image's top-left corner.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from forecaster.api import SceneContext

SYNTHETIC_SCENE_ID = "synthetic"
# Obstacle polygons come from the NOT-walkable mask. Blobs below MIN_OBSTACLE_AREA_M2 are
# dropped: on the shipped Luna masks every blob is either JPEG noise (< 0.01 m², mostly single
# pixels) or a real structure (> 1 m²), so 0.1 m² keeps a lamp post and drops the noise.
MIN_OBSTACLE_AREA_M2 = 0.1
# Douglas-Peucker tolerance of the contour simplification (about 1-2 px on SDD scales).
SIMPLIFY_TOLERANCE_M = 0.05


@dataclass(frozen=True)
class Scene:
    """Static world of one video (or the synthetic plaza).

    Attributes:
        scene_id: ``<scene>_<video>`` or ``synthetic``.
        meters_per_pixel: scale of ``walkable`` (and ``image`` when present).
        walkable: bool [H, W] on the pixel grid, True where the robot may drive.
        obstacles: static obstacle polygons, each float [P, 2] in metres (either winding). Loaded scenes
            list the boundaries of walkable pockets inside obstacles too (even-odd rule, see
            ``obstacles_from_mask``): fill all polygons at once to get the obstacle area.
        image: uint8 [H, W, 3] BGR reference image, or None (synthetic scene).
        data_root: the SDD root it was loaded from (None: synthetic or hand-made), where its forecaster
            context (labels, walkable mask) is read from.
    """

    scene_id: str
    meters_per_pixel: float
    walkable: np.ndarray
    obstacles: tuple[np.ndarray, ...] = ()
    image: np.ndarray | None = None
    data_root: str | None = None

    @property
    def shape_px(self) -> tuple[int, int]:
        return int(self.walkable.shape[0]), int(self.walkable.shape[1])

    @property
    def width_m(self) -> float:
        return self.walkable.shape[1] * self.meters_per_pixel

    @property
    def height_m(self) -> float:
        return self.walkable.shape[0] * self.meters_per_pixel

    def to_pixels(self, xy_m: np.ndarray) -> np.ndarray:
        return np.asarray(xy_m, dtype=float) / self.meters_per_pixel

    def to_meters(self, xy_px: np.ndarray) -> np.ndarray:
        return np.asarray(xy_px, dtype=float) * self.meters_per_pixel

    def is_walkable(self, xy_m: np.ndarray) -> np.ndarray:
        """bool [...] for points [..., 2] in metres; outside the image is not walkable."""
        px = np.floor(self.to_pixels(xy_m)).astype(int)
        h, w = self.shape_px
        inside = (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h)
        out = np.zeros(px.shape[:-1], dtype=bool)
        out[inside] = self.walkable[px[..., 1][inside], px[..., 0][inside]]
        return out

    def context(self) -> SceneContext:
        """What a forecaster may see of this scene: the same context as ``forecaster eval`` (one builder)."""
        from forecaster.data.scenes import scene_context

        return scene_context(self.scene_id, self.data_root, image=self.image, meters_per_pixel=self.meters_per_pixel,
                             walkable=self.walkable)


def _freeze(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)  # scenes are cached and shared between worlds
    return a


def obstacles_from_mask(walkable: np.ndarray, meters_per_pixel: float, min_area_m2: float = MIN_OBSTACLE_AREA_M2,
                        tolerance_m: float = SIMPLIFY_TOLERANCE_M) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """Obstacle polygons (metres) from the contours of the NOT-walkable mask, and the mask they imply.

    Polygons follow the even-odd rule: the boundary of a walkable pocket inside an obstacle (a
    courtyard, the inside of a ring wall) is listed like any other polygon, so fill them all
    together (``cv2.fillPoly`` with every polygon at once) to get the obstacle area; their
    edges are the obstacle surfaces either way. Blobs and pockets below ``min_area_m2`` are
    dropped (specks become walkable, tiny pockets blocked). The returned mask is the polygons
    rasterised, so mask and polygons agree to a pixel. Contour points are pixel centres, so a
    vertex is ``(col + 0.5, row + 0.5) * meters_per_pixel``.
    """
    blocked = (~np.asarray(walkable, dtype=bool)).astype(np.uint8)
    contours, _ = cv2.findContours(blocked, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    polys_px = []
    for c in contours:
        if cv2.contourArea(c) * meters_per_pixel**2 < min_area_m2:
            continue
        simple = cv2.approxPolyDP(c, max(tolerance_m / meters_per_pixel, 0.5), True)
        if len(simple) >= 3:
            polys_px.append(simple[:, 0, :])
    mask = np.ones(blocked.shape, np.uint8)
    if polys_px:
        cv2.fillPoly(mask, [p.astype(np.int32) for p in polys_px], 0)
    polys = tuple(_freeze((p.astype(float) + 0.5) * meters_per_pixel) for p in polys_px)
    return polys, mask.astype(bool)


@lru_cache(maxsize=16)
def _load_sdd_scene(scene_id: str, root: Path) -> Scene:
    from forecaster.data.scenes import load_scene_assets

    assets = load_scene_assets(scene_id, root)
    polys, walkable = obstacles_from_mask(assets.walkable, assets.meters_per_pixel)
    return Scene(scene_id, assets.meters_per_pixel, _freeze(walkable), polys, _freeze(assets.image), str(root))


def known_scenes(data: str | Path | None = None) -> list[str]:
    """Scene ids ``load_scene`` accepts: ``synthetic`` and every video under ``<root>/scenes``."""
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    return [SYNTHETIC_SCENE_ID] + sorted(p.name for p in (root / "scenes").glob("*") if (p / "reference.jpg").is_file())


def load_scene(scene_id: str, data: str | Path | None = None) -> Scene:
    """The Scene of one SDD video (cached per data root), or the default synthetic plaza.

    Raises ValueError listing the known ids for an unknown scene, DataRootError when the data
    root is missing.
    """
    if scene_id == SYNTHETIC_SCENE_ID:
        return synthetic_scene()
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    if not (root / "scenes" / scene_id / "reference.jpg").is_file():
        raise ValueError(f"unknown scene {scene_id!r}: no {root}/scenes/{scene_id}/reference.jpg; "
                         f"known scenes: {', '.join(known_scenes(root))}")
    return _load_sdd_scene(scene_id, root)


@lru_cache(maxsize=16)
def synthetic_scene(plaza_size_m: float = 14.0, meters_per_pixel: float = 0.05, wall_m: float = 0.0) -> Scene:
    """An empty square plaza (no image), walkable everywhere; ``wall_m > 0`` adds a wall of that thickness inside its edge.

    CrowdNav's circle-crossing world has no walls, hence the default.
    """
    if not plaza_size_m > 0 or not meters_per_pixel > 0 or wall_m < 0:
        raise ValueError(f"synthetic_scene: plaza_size_m and meters_per_pixel must be > 0 and wall_m >= 0, "
                         f"got {plaza_size_m}, {meters_per_pixel}, {wall_m}")
    n = int(round(plaza_size_m / meters_per_pixel))
    walkable = np.ones((n, n), dtype=bool)
    obstacles: tuple[np.ndarray, ...] = ()
    if wall_m > 0:
        w = max(1, int(round(wall_m / meters_per_pixel)))
        walkable[:w] = walkable[-w:] = False
        walkable[:, :w] = walkable[:, -w:] = False
        obstacles, walkable = obstacles_from_mask(walkable, meters_per_pixel)
    return Scene(SYNTHETIC_SCENE_ID, meters_per_pixel, _freeze(walkable), obstacles, None)


def clearance_map(scene: Scene) -> np.ndarray:
    """float [H, W]: distance (m) from each pixel centre to the nearest non-walkable pixel or the image edge."""
    padded = np.pad(scene.walkable.astype(np.uint8), 1)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    return dist * scene.meters_per_pixel


def free_points(scene: Scene, clearance_m: float, max_points: int = 2000, seed: int = 0) -> np.ndarray:
    """float [N, 2] metres: pixel centres with at least ``clearance_m`` to any obstacle, a seeded subsample.

    For picking robot starts and goals; empty when nothing is that clear.
    """
    rows, cols = np.nonzero(clearance_map(scene) >= clearance_m)
    pts = (np.stack([cols, rows], axis=1) + 0.5) * scene.meters_per_pixel
    if len(pts) > max_points:
        pts = pts[np.sort(np.random.default_rng(seed).choice(len(pts), max_points, replace=False))]
    return pts
