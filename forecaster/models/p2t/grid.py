"""Agent-centred, heading-aligned grid: world <-> local <-> cell transforms, expert paths, polar mapping.

Conventions (all positions in pixels of the scene's reference image unless ``GridSpec.cell_m``
is set, then cells are metric and converted with the per-scene scale):

* Agent frame: origin at the agent's newest observed position, +x along its heading,
  ``local = R(-heading) @ (world - origin)``. In image axes (y down) +y is the agent's right.
* Cell ``(row, col)`` of a ``size x size`` grid covers ``col = floor(x / cell + size / 2)``,
  ``row = floor(y / cell + size / 2)``; the agent sits in the centre cell ``(size // 2, size // 2)``
  and heading points along +col. Flat cell index = ``row * size + col``.
* A 4-connected cell path joins consecutive positions; the expert path is the future track
  discretised until it first leaves the grid (the last in-grid cell is then its end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # (drow, dcol): up, down, left, right; action 4 = end


@dataclass(frozen=True)
class GridSpec:
    """Geometry of the planning grid.

    Attributes:
        size: cells per side (odd, so the agent sits in a cell centre; P2T: 25).
        cell_px: cell side in pixels (P2T: 40). Ignored when ``cell_m`` is set.
        cell_m: optional cell side in metres (metric grid, converted with each scene's scale).
        crop_per_cell: scene-crop pixels per cell (crop side = size * crop_per_cell).
        orientations: orientation bins of the motion branch.
        distances: distance bins of the motion branch (radii 0..distances-1 in cells).
    """

    size: int = 25
    cell_px: float = 40.0
    cell_m: float | None = None
    crop_per_cell: int = 4
    orientations: int = 32
    distances: int = 19

    def __post_init__(self) -> None:
        if self.size < 1 or self.size % 2 == 0:
            raise ValueError(f"GridSpec.size must be a positive odd number, got {self.size}")
        if self.distances < 2 or self.orientations < 2:
            raise ValueError("GridSpec needs at least 2 orientation and 2 distance bins")

    @property
    def cells(self) -> int:
        return self.size * self.size

    @property
    def centre(self) -> int:
        return self.size // 2

    @property
    def centre_index(self) -> int:
        return self.centre * self.size + self.centre

    @property
    def crop_size(self) -> int:
        return self.size * self.crop_per_cell

    def cell_size_px(self, meters_per_pixel: np.ndarray | float) -> np.ndarray:
        """Cell side in pixels, per sample [N] (constant for a pixel grid)."""
        mpp = np.asarray(meters_per_pixel, dtype=float)
        if self.cell_m is None:
            return np.full(mpp.shape, float(self.cell_px))
        return self.cell_m / mpp

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    def tag(self) -> str:
        unit = f"{self.cell_m:g}m" if self.cell_m is not None else f"{self.cell_px:g}px"
        return f"g{self.size}_{unit}_c{self.crop_per_cell}_o{self.orientations}_d{self.distances}"


def heading_from_history(history: np.ndarray, min_disp: float = 2.0) -> np.ndarray:
    """Heading [N] (rad, atan2(dy, dx)) from the newest 4 points, else the whole history, else 0.

    ``history``: [N, T, 2], oldest first; NaN rows (not yet observed) are ignored.
    """
    h = np.asarray(history, dtype=float)
    n, t = h.shape[:2]
    filled = fill_history(h)
    recent = filled[:, -1] - filled[:, max(0, t - 4)]
    whole = filled[:, -1] - filled[:, 0]
    use = np.where((np.linalg.norm(recent, axis=1) >= min_disp)[:, None], recent, whole)
    ok = np.linalg.norm(use, axis=1) >= min_disp
    return np.where(ok, np.arctan2(use[:, 1], use[:, 0]), 0.0)


BACKFILL_FIT_POINTS = 4  # observed points the back-extrapolation velocity is fitted on


def fill_history(history: np.ndarray) -> np.ndarray:
    """Fill missing history rows of agents seen for fewer than T steps.

    Leading NaN rows are back-extrapolated at the velocity fitted (least squares) on the first
    ``BACKFILL_FIT_POINTS`` observed points, so a walker seen for 2 steps looks like a walker, not
    like one who stood still and just started (issue 14; holding the first point made ``p2t``
    predict newly seen agents slow or stopping). One observed point: held. Interior gaps: hold
    the last observed point. No observed point: zeros.
    """
    h = np.array(history, dtype=float, copy=True)
    valid = np.isfinite(h).all(axis=-1)
    t_all = np.arange(h.shape[1], dtype=float)
    for i in np.nonzero(~valid.all(axis=1))[0]:
        if not valid[i].any():
            h[i] = 0.0
            continue
        obs = np.nonzero(valid[i])[0]
        first = obs[0]
        fit = obs[:BACKFILL_FIT_POINTS]
        if len(fit) >= 2:
            t = t_all[fit] - t_all[fit].mean()
            v = (t[:, None] * (h[i, fit] - h[i, fit].mean(0))).sum(0) / (t ** 2).sum()
        else:
            v = np.zeros(h.shape[-1])
        h[i, :first] = h[i, first] + (t_all[:first] - first)[:, None] * v
        last = h[i, first].copy()
        for k in range(first, h.shape[1]):  # hold interior gaps
            if valid[i, k]:
                last = h[i, k]
            else:
                h[i, k] = last
    return h


def rotation(heading: np.ndarray) -> np.ndarray:
    """[N, 2, 2] rotations R(heading) (local -> world)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def world_to_local(points: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """points [N, ..., 2] world -> agent frame, for origins [N, 2] and headings [N]."""
    p = np.asarray(points, dtype=float)
    extra = p.ndim - 2
    o = origin.reshape(origin.shape[0], *([1] * extra), 2)
    r = rotation(heading)  # R^T applied: local = R^T (p - o)
    r = r.reshape(r.shape[0], *([1] * extra), 2, 2)
    return np.einsum("...ji,...j->...i", r, p - o)


def local_to_world(points: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_local`."""
    p = np.asarray(points, dtype=float)
    extra = p.ndim - 2
    o = origin.reshape(origin.shape[0], *([1] * extra), 2)
    r = rotation(heading).reshape(origin.shape[0], *([1] * extra), 2, 2)
    return np.einsum("...ij,...j->...i", r, p) + o


def local_to_cell(local: np.ndarray, size: int, cell: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) integer arrays for local points [N, ..., 2]; may fall outside [0, size)."""
    c = np.asarray(cell, dtype=float)
    c = c.reshape(c.shape + (1,) * (local.ndim - 1 - c.ndim)) if c.ndim else c
    col = np.floor(local[..., 0] / c + size / 2.0).astype(np.int64)
    row = np.floor(local[..., 1] / c + size / 2.0).astype(np.int64)
    return row, col


def cell_centres_local(size: int) -> np.ndarray:
    """[size*size, 2] local (x, y) of cell centres in cell units, flat index order."""
    k = np.arange(size) - size // 2
    yy, xx = np.meshgrid(k, k, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel()], axis=-1).astype(float)


def cells_to_world(flat: np.ndarray, size: int, cell: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """World positions [N, ..., 2] of flat cell indices [N, ...] (negative indices -> NaN)."""
    flat = np.asarray(flat)
    valid = flat >= 0
    f = np.where(valid, flat, 0)
    row, col = f // size, f % size
    c = np.asarray(cell, dtype=float).reshape(-1, *([1] * (flat.ndim - 1)))
    local = np.stack([(col - size // 2) * c, (row - size // 2) * c], axis=-1)
    w = local_to_world(local, origin, heading)
    w[~valid] = np.nan
    return w


def clip_to_grid(row: np.ndarray, col: np.ndarray, size: int) -> np.ndarray:
    """Flat index after clipping (row, col) to the grid border."""
    return np.clip(row, 0, size - 1) * size + np.clip(col, 0, size - 1)


def connect_cells(cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """A 4-connected path through the given cells (consecutive duplicates dropped).

    Between two cells, steps follow the straight segment joining their centres: at each
    step the axis whose next cell boundary the segment crosses first is taken.
    """
    out: list[tuple[int, int]] = []
    for r, c in cells:
        if not out:
            out.append((r, c))
            continue
        r0, c0 = out[-1]
        dr, dc = r - r0, c - c0
        if dr == 0 and dc == 0:
            continue
        sr, sc = int(np.sign(dr)), int(np.sign(dc))
        nr, nc = abs(dr), abs(dc)
        i = j = 0
        while i < nr or j < nc:
            # parameter along the segment at which the next row / column boundary is crossed
            tr = (i + 0.5) / nr if i < nr else math.inf
            tc = (j + 0.5) / nc if j < nc else math.inf
            if tc <= tr:
                j += 1
                out.append((out[-1][0], out[-1][1] + sc))
            else:
                i += 1
                out.append((out[-1][0] + sr, out[-1][1]))
    return out


def expert_path(local_future: np.ndarray, size: int, cell: float) -> tuple[list[int], bool]:
    """Flat cell path from the centre cell through the future points [T, 2] (local frame).

    Returns (path, left_grid): the path is cut where it first leaves the grid.
    """
    row, col = local_to_cell(local_future[None], size, np.array([cell]))
    cells = [(size // 2, size // 2)] + list(zip(row[0].tolist(), col[0].tolist()))
    path = connect_cells(cells)
    out: list[int] = []
    left = False
    for r, c in path:
        if not (0 <= r < size and 0 <= c < size):
            left = True
            break
        out.append(r * size + c)
    return out, left


def polar_to_grid_matrix(size: int, orientations: int, distances: int, dist_step: float = 1.0) -> np.ndarray:
    """[size*size, orientations*distances] bilinear weights from polar bins to cell centres.

    Orientation bin o is at angle ``2*pi*o/orientations`` (local frame, 0 = heading; periodic);
    distance bin d at radius ``d * dist_step`` cells (clamped to the last bin). Each cell centre
    takes the weighted sum of its two nearest orientations x two nearest distances.
    """
    xy = cell_centres_local(size)
    r = np.hypot(xy[:, 0], xy[:, 1]) / dist_step
    phi = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2 * np.pi) / (2 * np.pi / orientations)
    o0 = np.floor(phi).astype(int) % orientations
    wo = phi - np.floor(phi)
    o1 = (o0 + 1) % orientations
    r = np.minimum(r, distances - 1)
    d0 = np.minimum(np.floor(r).astype(int), distances - 2)
    wd = r - d0
    d1 = d0 + 1
    m = np.zeros((size * size, orientations * distances))
    idx = np.arange(size * size)
    for o, w_o in ((o0, 1 - wo), (o1, wo)):
        for d, w_d in ((d0, 1 - wd), (d1, wd)):
            np.add.at(m, (idx, o * distances + d), w_o * w_d)
    return m
