"""Global reference path over the walkable mask, and the static-obstacle points the MPC avoids.

The grid planner runs once per episode (``MPCController.reset``):

1. the scene's walkable mask (with its obstacle polygons burnt in) gets a Euclidean
   distance transform, so every pixel knows its clearance to the nearest non-walkable pixel
   (outside the image counts as non-walkable);
2. the clearance is sampled at the centres of a coarse grid (``cell_m``); a cell is free when
   its clearance is at least ``inflate_m`` (robot radius + static margin) — the
   "coarsened, robot-radius-inflated mask";
3. ``scipy.sparse.csgraph.dijkstra`` runs once from the goal over the 8-connected free cells
   (edge cost = length, raised near walls so the path keeps to the middle of passages), which
   gives the shortest path from *every* cell to the goal: re-routing later costs nothing;
4. the cell path is string-pulled (line of sight on the free grid) and resampled every
   ``ds_m`` metres as a :class:`ReferencePath`.

``obstacle_points`` samples the boundary of the non-walkable region every ``spacing_m``
metres; the MPC takes the ones nearest to its previous plan as fixed constraint slots.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from testbed.world.scene import Scene

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))  # each undirected 8-neighbour edge once


def walkable_with_obstacles(scene: Scene) -> np.ndarray:
    """bool [H, W]: the scene's walkable mask with its obstacle polygons burnt in as not walkable."""
    mask = np.asarray(scene.walkable, dtype=bool).copy()
    if scene.obstacles:
        img = mask.astype(np.uint8)
        polys = [np.round(scene.to_pixels(np.asarray(p, float))).astype(np.int32) for p in scene.obstacles]
        cv2.fillPoly(img, polys, 0)
        mask = img.astype(bool)
    return mask


@dataclass(frozen=True)
class CostGrid:
    """Coarse planning grid (cell centres at ``(i + 0.5) * cell_m``).

    Attributes:
        cell_m: cell side in metres.
        clearance_m: float [h, w] distance from each cell centre to the nearest non-walkable pixel.
        free: bool [h, w] cells the robot's inflated disc fits in (clearance >= inflate_m).
        inflate_m: the inflation radius used for ``free``.
    """

    cell_m: float
    clearance_m: np.ndarray
    free: np.ndarray
    inflate_m: float

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.free.shape[0]), int(self.free.shape[1])

    def cell_of(self, xy_m: np.ndarray) -> tuple[int, int]:
        """(row, col) of the cell containing ``xy_m``, clipped to the grid."""
        h, w = self.shape
        col = int(np.clip(np.floor(xy_m[0] / self.cell_m), 0, w - 1))
        row = int(np.clip(np.floor(xy_m[1] / self.cell_m), 0, h - 1))
        return row, col

    def centre(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.stack([(np.asarray(cols) + 0.5) * self.cell_m, (np.asarray(rows) + 0.5) * self.cell_m], axis=-1)

    def segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True when every cell under the segment a-b (sampled every cell/3) is free."""
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (self.cell_m / 3.0))) + 1)
        pts = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        h, w = self.shape
        cols = np.clip(np.floor(pts[:, 0] / self.cell_m).astype(int), 0, w - 1)
        rows = np.clip(np.floor(pts[:, 1] / self.cell_m).astype(int), 0, h - 1)
        return bool(self.free[rows, cols].all())


def build_cost_grid(scene: Scene, cell_m: float, inflate_m: float) -> CostGrid:
    """Clearance of every coarse cell centre, from an exact distance transform of the fine mask."""
    mask = walkable_with_obstacles(scene)
    padded = np.pad(mask, 1, constant_values=False).astype(np.uint8)  # outside the image blocks
    dist_px = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    mpp = scene.meters_per_pixel
    h = max(1, int(np.floor(scene.height_m / cell_m)))
    w = max(1, int(np.floor(scene.width_m / cell_m)))
    rows_px = np.clip(((np.arange(h) + 0.5) * cell_m / mpp).astype(int), 0, mask.shape[0] - 1)
    cols_px = np.clip(((np.arange(w) + 0.5) * cell_m / mpp).astype(int), 0, mask.shape[1] - 1)
    clearance = dist_px[np.ix_(rows_px, cols_px)].astype(float) * mpp
    return CostGrid(cell_m, clearance, clearance >= inflate_m, inflate_m)


@dataclass(frozen=True)
class ReferencePath:
    """A polyline resampled every ``ds_m``: ``points`` [P, 2] metres, ``s_m`` [P] arc length.

    Attributes:
        points: float [P, 2] metres, from the start to the goal.
        s_m: float [P] cumulative arc length (0 at the start).
        found: False when no grid path existed and this is the straight line to the goal.
    """

    points: np.ndarray
    s_m: np.ndarray
    found: bool = True

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    @staticmethod
    def from_polyline(vertices: np.ndarray, ds_m: float = 0.1, found: bool = True) -> "ReferencePath":
        v = np.asarray(vertices, dtype=float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(v, axis=0), axis=1) > 1e-9])
        v = v[keep]
        if len(v) == 1:
            return ReferencePath(v.copy(), np.zeros(1), found)
        seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
        s_v = np.concatenate([[0.0], np.cumsum(seg)])
        s = np.append(np.arange(0.0, s_v[-1], ds_m), s_v[-1])
        pts = np.stack([np.interp(s, s_v, v[:, 0]), np.interp(s, s_v, v[:, 1])], axis=1)
        return ReferencePath(pts, s, found)

    def sample(self, s_m: np.ndarray) -> np.ndarray:
        """Points [n, 2] at arc lengths ``s_m`` (clipped to [0, length])."""
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        return np.stack([np.interp(s, self.s_m, self.points[:, 0]), np.interp(s, self.s_m, self.points[:, 1])], axis=-1)

    def tangent(self, s_m: np.ndarray) -> np.ndarray:
        """Unit direction [n, 2] of the path at arc lengths ``s_m`` (central difference over ±0.2 m)."""
        if self.length_m <= 0:
            return np.tile([1.0, 0.0], (np.size(s_m), 1))
        s = np.asarray(s_m, dtype=float)
        h = min(0.2, self.length_m / 2)
        lo = np.clip(s - h, 0.0, self.length_m - 2 * h)
        d = self.sample(lo + 2 * h) - self.sample(lo)
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        return np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), [1.0, 0.0])

    def project(self, xy_m: np.ndarray, s_hint_m: float = 0.0, back_m: float = 1.0, ahead_m: float = 4.0) -> tuple[float, float]:
        """(arc length, distance) of the path point nearest ``xy_m`` within [s_hint - back, s_hint + ahead]."""
        lo = np.searchsorted(self.s_m, s_hint_m - back_m)
        hi = max(lo + 1, np.searchsorted(self.s_m, s_hint_m + ahead_m, side="right"))
        d = np.linalg.norm(self.points[lo:hi] - np.asarray(xy_m)[None], axis=1)
        i = int(np.argmin(d))
        return float(self.s_m[lo + i]), float(d[i])


class GlobalPlanner:
    """Shortest paths to one goal on a :class:`CostGrid` (Dijkstra once, paths from anywhere after)."""

    def __init__(self, grid: CostGrid, goal_xy_m: np.ndarray, wall_weight: float = 2.0, preferred_clearance_m: float = 1.0):
        self.grid = grid
        self.goal = np.asarray(goal_xy_m, dtype=float)
        h, w = grid.shape
        idx = np.arange(h * w).reshape(h, w)
        # cost multiplier per cell: 1 in the open, up to 1 + wall_weight at the inflation limit
        excess = np.clip((preferred_clearance_m - grid.clearance_m) / max(preferred_clearance_m - grid.inflate_m, 1e-6), 0, 1)
        penalty = 1.0 + wall_weight * excess
        rows, cols, vals = [], [], []
        for dr, dc in _NEIGHBOURS:
            r0, r1 = max(0, -dr), h - max(0, dr)
            c0, c1 = max(0, -dc), w - max(0, dc)
            a = idx[r0:r1, c0:c1]
            b = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            ok = grid.free[r0:r1, c0:c1] & grid.free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            length = grid.cell_m * (np.sqrt(2.0) if dr and dc else 1.0)
            cost = length * 0.5 * (penalty[r0:r1, c0:c1] + penalty[r0 + dr : r1 + dr, c0 + dc : c1 + dc])
            rows.append(a[ok])
            cols.append(b[ok])
            vals.append(cost[ok])
        n = h * w
        graph = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
        self.goal_cell = self._nearest_free(self.goal, reachable=None)
        if self.goal_cell is None:
            self.dist = np.full(n, np.inf)
            self.pred = np.full(n, -9999)
        else:
            self.dist, self.pred = dijkstra(graph, directed=False, indices=self.goal_cell, return_predecessors=True)

    def _nearest_free(self, xy: np.ndarray, reachable: np.ndarray | None, search_m: float = 3.0) -> int | None:
        """Flat index of the free (and, if given, reachable) cell nearest ``xy`` within ``search_m``."""
        g = self.grid
        h, w = g.shape
        r, c = g.cell_of(xy)
        k = int(np.ceil(search_m / g.cell_m))
        r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        ok = g.free[r0:r1, c0:c1]
        if reachable is not None:
            ok = ok & reachable.reshape(h, w)[r0:r1, c0:c1]
        if not ok.any():
            return None
        centres = g.centre(rr[ok], cc[ok])
        d = np.linalg.norm(centres - xy[None], axis=1)
        j = int(np.argmin(d))  # argmin takes the first of ties: deterministic
        return int(rr[ok][j] * w + cc[ok][j])

    def path_from(self, start_xy_m: np.ndarray, ds_m: float = 0.1) -> ReferencePath:
        """String-pulled shortest path from ``start_xy_m`` to the goal (straight line if none exists).

        ``found`` is True only when the free cell nearest the start is itself connected to the goal;
        a start in a pocket walled off from the goal gets a best-effort path (hopping to the nearest
        connected cell, possibly through the wall) with ``found=False``.
        """
        start = np.asarray(start_xy_m, dtype=float)
        cell = self._nearest_free(start, reachable=np.isfinite(self.dist))
        if cell is None:
            return ReferencePath.from_polyline(np.stack([start, self.goal]), ds_m, found=False)
        own = self._nearest_free(start, reachable=None)
        connected = own is not None and bool(np.isfinite(self.dist[own]))
        w = self.grid.shape[1]
        chain = [cell]
        while chain[-1] != self.goal_cell:
            chain.append(int(self.pred[chain[-1]]))
        chain_arr = np.asarray(chain)
        centres = self.grid.centre(chain_arr // w, chain_arr % w)
        pts = np.vstack([start[None], centres, self.goal[None]])
        return ReferencePath.from_polyline(self._string_pull(pts), ds_m, found=connected)

    def _string_pull(self, pts: np.ndarray) -> np.ndarray:
        """Greedy line-of-sight shortcutting; the first and last points are kept as they are."""
        out = [pts[0]]
        i, n = 0, len(pts)
        while i < n - 1:
            j = i + 1
            # walk forward while the next point is still visible from pts[i]
            k = j + 1
            while k < n and self.grid.segment_free(pts[i], pts[k]):
                j = k
                k += 1
            out.append(pts[j])
            i = j
        return np.asarray(out)


def obstacle_points(scene: Scene, spacing_m: float) -> np.ndarray:
    """float [Q, 2]: boundary pixels of the non-walkable region (image border included), ~``spacing_m`` apart."""
    mask = np.pad(walkable_with_obstacles(scene), 1, constant_values=False).astype(np.uint8)
    grown = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    rows, cols = np.nonzero((grown > 0) & (mask == 0))  # blocked pixels touching walkable ones
    if rows.size == 0:
        return np.zeros((0, 2))
    xy = np.stack([cols - 1 + 0.5, rows - 1 + 0.5], axis=1) * scene.meters_per_pixel
    keys = np.floor(xy / spacing_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return xy[np.sort(first)]


class ObstacleIndex:
    """KD-tree over obstacle points; picks the ``n`` nearest to a set of query points (e.g. a plan)."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        self.tree = cKDTree(self.points) if len(self.points) else None

    def nearest_to(self, queries: np.ndarray, n: int, radius_m: float) -> np.ndarray:
        """Up to ``n`` points [m, 2], those with the smallest distance to any query (within ``radius_m``)."""
        if self.tree is None or n == 0:
            return np.zeros((0, 2))
        k = min(n, len(self.points))
        d, i = self.tree.query(np.asarray(queries, float), k=k, distance_upper_bound=radius_m)
        d, i = np.atleast_2d(d).ravel(), np.atleast_2d(i).ravel()
        ok = np.isfinite(d)
        if not ok.any():
            return np.zeros((0, 2))
        d, i = d[ok], i[ok]
        order = np.lexsort((i, d))  # by distance, ties by index: deterministic
        _, first = np.unique(i[order], return_index=True)
        chosen = i[order][np.sort(first)][:n]
        return self.points[chosen]
