"""``Scene``: the static world of an episode — image, metres per pixel, walkable mask, obstacles.

World frame (DESIGN.md): metres, ``world = pixel * meters_per_pixel``, x along image
columns, y along image rows, origin at the image's top-left corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forecaster.api import SceneContext


@dataclass(frozen=True)
class Scene:
    """Static world of one video (or the synthetic plaza).

    Attributes:
        scene_id: ``<scene>_<video>`` or ``synthetic``.
        meters_per_pixel: scale of ``walkable`` (and ``image`` when present).
        walkable: bool [H, W] on the pixel grid, True where the robot may drive.
        obstacles: static obstacle polygons, each float [P, 2] in metres (counter-clockwise or not).
        image: uint8 [H, W, 3] BGR reference image, or None (synthetic scene).
    """

    scene_id: str
    meters_per_pixel: float
    walkable: np.ndarray
    obstacles: tuple[np.ndarray, ...] = ()
    image: np.ndarray | None = None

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
        """What a forecaster may see of this scene."""
        return SceneContext(self.scene_id, self.image, self.meters_per_pixel, self.walkable)
