"""Scene assets of one SDD video: reference image, segmentation masks, on-road mask, scale."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from forecaster.api import SceneContext
from forecaster.data.root import require_file, resolve_data_root
from forecaster.data.scales import meters_per_pixel

# luna_segmentation.jpg: black = walkable/open, white = obstacle/building, grey between.
# JPEG noise is removed by a threshold; 128 splits the two clusters on every scene checked.
OBSTACLE_THRESHOLD = 128


def read_image(path: Path, what: str, grey: bool = False) -> np.ndarray:
    img = cv2.imread(str(require_file(path, what)), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot decode {what} (expected an image file)")
    return img


def obstacle_mask_from_segmentation(seg: np.ndarray, threshold: int = OBSTACLE_THRESHOLD) -> np.ndarray:
    """bool [H, W], True where the Luna segmentation marks an obstacle (bright)."""
    if seg.ndim == 3:
        seg = seg.mean(axis=2)
    return np.asarray(seg) >= threshold


@dataclass(frozen=True)
class SceneAssets:
    """Images and masks of one video, all at ``reference.jpg`` size.

    Attributes:
        scene_id: ``<scene>_<video>``; image: uint8 [H,W,3] BGR; meters_per_pixel: float;
        walkable: bool [H,W] from the thresholded Luna segmentation;
        ynet_mask: uint8 [H,W] labels 1-5 or None; onroad: bool [H,W] (P2T mask) or None.
    """

    scene_id: str
    image: np.ndarray
    meters_per_pixel: float
    walkable: np.ndarray
    ynet_mask: np.ndarray | None
    onroad: np.ndarray | None

    def context(self) -> SceneContext:
        return SceneContext(self.scene_id, self.image, self.meters_per_pixel, self.walkable, self.ynet_mask)


def scene_context(scene_id: str, data: str | Path | None = None, *, image: np.ndarray | None = None,
                  meters_per_pixel: float = 1.0, walkable: np.ndarray | None = None) -> SceneContext:
    """The :class:`SceneContext` a forecaster gets for a scene: the one builder for ``forecaster eval``
    and the testbed loop (testbed/world/scene.py ``Scene.context``), so both see the same inputs.

    An SDD video (``image`` given, or no ``walkable``): the video's reference image, the thresholded
    Luna walkable mask and the Y-Net label map, loaded from the data root (``data`` or
    ``$LOOPCAST_SDD``) and cached per (video, root); the arrays are read-only. A scene without an
    image (the synthetic plaza): no image, no labels, the given ``walkable`` at ``meters_per_pixel``.
    """
    if image is None and walkable is not None:
        return SceneContext(scene_id, None, meters_per_pixel, walkable)
    return _sdd_context(scene_id, resolve_data_root(data))


@lru_cache(maxsize=16)
def _sdd_context(scene_id: str, root: Path) -> SceneContext:
    ctx = load_scene_assets(scene_id, root).context()
    for a in (ctx.image, ctx.walkable, ctx.semantic):
        if a is not None:
            a.setflags(write=False)  # cached and shared between callers
    return ctx


def scene_dir(scene_id: str, data: str | Path | None = None) -> Path:
    root = resolve_data_root(data)
    d = root / "scenes" / scene_id
    if not d.is_dir():
        known = sorted(p.name for p in (root / "scenes").glob("*") if p.is_dir())
        raise KeyError(f"unknown scene {scene_id!r}: {d} does not exist; known scenes: {', '.join(known)}")
    return d


def load_onroad_mask(scene_id: str, data: str | Path | None = None) -> np.ndarray | None:
    p = scene_dir(scene_id, data) / "p2t_onroad_mask.png"
    return read_image(p, "P2T on-road mask", grey=True) > 127 if p.is_file() else None


def load_scene_assets(scene_id: str, data: str | Path | None = None) -> SceneAssets:
    root = resolve_data_root(data)
    d = scene_dir(scene_id, root)
    image = read_image(d / "reference.jpg", f"reference image of {scene_id}")
    seg = read_image(d / "luna_segmentation.jpg", f"segmentation of {scene_id}", grey=True)
    seg = _match_size(seg, image.shape[:2], d / "luna_segmentation.jpg")
    ynet_path = d / "ynet_mask.png"
    ynet = _match_size(read_image(ynet_path, "Y-Net mask", grey=True), image.shape[:2], ynet_path) if ynet_path.is_file() else None
    onroad = load_onroad_mask(scene_id, root)
    onroad = None if onroad is None else _match_size(onroad.astype(np.uint8), image.shape[:2], d / "p2t_onroad_mask.png") > 0
    return SceneAssets(scene_id, image, meters_per_pixel(root, scene_id), ~obstacle_mask_from_segmentation(seg), ynet, onroad)


def _match_size(mask: np.ndarray, shape: tuple[int, int], path: Path) -> np.ndarray:
    """Some shipped masks are off by a pixel or two from reference.jpg; resize those, refuse real mismatches."""
    if mask.shape[:2] == shape:
        return mask
    if abs(mask.shape[0] - shape[0]) > 0.02 * shape[0] or abs(mask.shape[1] - shape[1]) > 0.02 * shape[1]:
        raise ValueError(f"{path}: size {mask.shape[:2]} does not match reference.jpg {shape}")
    return cv2.resize(mask, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
