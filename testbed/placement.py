"""Start/goal helpers: robot crossings on walkable ground that cut across the crowd's dominant flow."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forecaster.data.annotations import load_annotations, resample
from testbed.control.global_path import GlobalPlanner, build_cost_grid
from testbed.scene import Scene

MOVING_SPEED_MPS = 0.3


@dataclass(frozen=True)
class Crossing:
    """One robot crossing. Attributes: start_s (video time), duration_s, start (x, y, θ) m, goal (x, y) m,
    flow_rad (dominant flow axis)."""

    start_s: float
    duration_s: float
    start: tuple[float, float, float]
    goal: tuple[float, float]
    flow_rad: float


def dominant_flow(velocities: np.ndarray) -> float:
    """Axis (radians, mod π) of the principal eigenvector of Σ v vᵀ over moving agents: the main walking direction."""
    v = velocities[np.linalg.norm(velocities, axis=1) > MOVING_SPEED_MPS]
    if len(v) < 2:
        return 0.0
    w, vec = np.linalg.eigh(v.T @ v)
    axis = vec[:, np.argmax(w)]
    return float(np.arctan2(axis[1], axis[0]))


def _clear(scene: Scene, p: np.ndarray, radius_m: float) -> bool:
    """p and a ring of points at ``radius_m`` around it are walkable."""
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = p + radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return bool(scene.is_walkable(p[None]).all() and scene.is_walkable(ring).all())


def crossings(scene: Scene, scene_id: str, data, n: int, duration_s: float, seed: int = 0,
              length_m: float = 12.0, n_start_times: int = 3, clearance_m: float = 0.8,
              min_duration_s: float = 12.0) -> list[Crossing]:
    """``n`` crossings over ``n_start_times`` start times spread across the recording, seeded.

    Recordings shorter than ``duration_s`` (quad_*: 17 s) get one start time and the whole
    annotated span as the episode (at least ``min_duration_s``).

    Each crossing is a ``length_m`` segment perpendicular to the window's dominant flow, centred on
    a point where agents actually walk in that window, with both ends walkable (with clearance)
    and no agent within 1.5 m of the start at the start time, and a collision-free grid path between
    them for a disc of ``clearance_m / 2`` (the MPC's global planner) — a wall between start and goal
    would make the episode unwinnable.
    """
    ann = load_annotations(scene_id, data)
    mpp = scene.meters_per_pixel
    tracks = resample(ann, 0.4)
    pos = tracks.positions_px * mpp
    first_s = float(ann.frame.min()) / 30.0
    first_s = float(np.ceil(first_s / 0.4) * 0.4)  # on the 0.4 s grid, inside the annotated span
    last_s = float(tracks.times_s[-1])
    if last_s - first_s < duration_s:
        duration_s = float(np.floor((last_s - first_s - 0.1) * 10) / 10)
        n_start_times = 1
    if duration_s < min_duration_s:
        raise ValueError(f"scene {scene_id}: the recording spans {first_s:.1f}-{last_s:.1f} s, shorter than "
                         f"the shortest episode ({min_duration_s} s)")
    starts = np.linspace(first_s, last_s - duration_s, n_start_times) if n_start_times > 1 else np.array([first_s])
    starts = np.floor(starts / 0.4 + 1e-9) * 0.4
    rng = np.random.default_rng(seed)
    grid = build_cost_grid(scene, 0.2, clearance_m / 2)
    out: list[Crossing] = []
    for j in range(n):
        s = float(starts[j % len(starts)])
        i0, i1 = int(round(s / 0.4)), int(round((s + duration_s) / 0.4))
        win = pos[:, i0:i1 + 1]
        vel = np.diff(win, axis=1).reshape(-1, 2) / 0.4
        vel = vel[np.isfinite(vel).all(axis=1)]
        flow = dominant_flow(vel)
        pts = win.reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        now = pos[:, i0]
        now = now[np.isfinite(now).all(axis=1)]
        perp = np.array([-np.sin(flow), np.cos(flow)])
        for _ in range(200):
            if len(pts) == 0:
                break
            centre = pts[rng.integers(len(pts))] + rng.normal(0.0, 1.0, 2)
            sign = 1.0 if rng.random() < 0.5 else -1.0
            a, b = centre - sign * perp * length_m / 2, centre + sign * perp * length_m / 2
            if not (_clear(scene, a, clearance_m) and _clear(scene, b, clearance_m)):
                continue
            if len(now) and np.min(np.linalg.norm(now - a, axis=1)) < 1.5:
                continue
            if not GlobalPlanner(grid, b).path_from(a).found:
                continue
            heading = float(np.arctan2(*(b - a)[::-1]))
            out.append(Crossing(s, duration_s, (float(a[0]), float(a[1]), heading), (float(b[0]), float(b[1])), flow))
            break
        else:
            raise ValueError(f"scene {scene_id}: no walkable {length_m} m crossing found at t={s:.1f} s after 200 tries")
    return out
