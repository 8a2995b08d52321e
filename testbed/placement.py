"""Scenario construction helpers, in one place: the circle crossing, robot crossings of an SDD crowd's
dominant flow, the busiest clear line of a scene, and a free standing point."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecaster.constants import RAW_FPS
from forecaster.data.annotations import load_annotations, resample
from testbed.control.global_path import GlobalPlanner, build_cost_grid
from testbed.scenario.spec import Scenario, SyntheticCrowd
from testbed.world.crowd import AgentTracks, tracks_from_annotations
from testbed.world.scene import Scene, clearance_map, free_points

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


def circle_crossing(name: str = "circle_crossing", seed: int = 0, duration_s: float = 20.0, crowd_mode: str = "reactive",
                    num_agents: int = 6, plaza_size_m: float = 14.0, controller: str = "mpc") -> Scenario:
    """CrowdNav-style circle crossing on the empty synthetic plaza (the embedded default, no data).

    ``num_agents`` social-force pedestrians start on a 4 m circle and walk to the opposite side
    (the seed changes their angles and speeds); the robot crosses the circle through its centre,
    from 4.5 m below it to 4.5 m above (image rows), so it starts and ends outside the circle.
    """
    c = plaza_size_m / 2.0
    return Scenario(name=name, scene_id="synthetic", agent_source="synthetic", duration_s=duration_s,
                    robot_start=(c, c + 4.5, -math.pi / 2), goal=(c, c - 4.5), crowd_mode=crowd_mode, seed=seed,
                    synthetic=SyntheticCrowd(layout="circle", num_agents=num_agents, radius_m=4.0, plaza_size_m=plaza_size_m),
                    controller=controller)


def standing_point(scene: Scene, tracks: AgentTracks, clearance_m: float = 1.0) -> tuple[float, float]:
    """A walkable point at least ``clearance_m`` from obstacles and 1 m clear of every agent at the start."""
    pts = free_points(scene, clearance_m)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    if len(at0):
        gap = np.linalg.norm(pts[:, None] - at0[None], axis=2).min(axis=1)
        pts = pts[gap > 1.0 + tracks.radius_m.max(initial=0.3)]
    if len(pts) == 0:
        raise ValueError(f"scene {scene.scene_id!r}: no walkable point {clearance_m} m clear of obstacles and agents")
    return float(pts[0, 0]), float(pts[0, 1])


def busiest_line(scene_id: str = "little_0", data: str | Path | None = None, duration_s: float = 20.0,
                 start_s: float | None = None, crowd_mode: str = "replay", controller: str = "straight") -> Scenario:
    """A ready episode on any scene: a clear start and a goal 8-14 m away along a clear straight line,
    the pair chosen (deterministically) where the most moving logged agents pass near the line.
    ``start_s`` None starts at the first annotated frame; ``scene_id='synthetic'`` is the circle crossing."""
    if scene_id == "synthetic":
        return circle_crossing(duration_s=duration_s, crowd_mode=crowd_mode, controller=controller)
    from forecaster.data.root import resolve_data_root
    from testbed.world.scene import load_scene
    from testbed.world.sources import cached_annotations

    root = resolve_data_root(data)
    scene = load_scene(scene_id, root)
    ann = cached_annotations(scene_id, root)
    start_s = float(ann.frame.min()) / RAW_FPS if start_s is None else float(start_s)
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, start_s, duration_s, 0.4)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    window = tracks.positions_m[:, tracks.history_steps:]
    moving = np.linalg.norm(np.diff(window, axis=1), axis=2) > 0.3 * 0.4  # parked cars are not traffic
    traffic = window[:, 1:][moving]
    clear = clearance_map(scene)
    pts = free_points(scene, 1.0, max_points=300)
    pts = pts[np.random.default_rng(0).permutation(len(pts))]  # candidates spread over the scene, not row by row
    best, best_score = None, -1
    for s in pts[:60]:
        if len(at0) and np.min(np.linalg.norm(at0 - s, axis=1)) < 2.5:
            continue
        d = np.linalg.norm(pts - s, axis=1)
        for g in pts[(d > 8.0) & (d < 14.0)][:40]:
            line = s + np.linspace(0, 1, 60)[:, None] * (g - s)
            px = np.floor(scene.to_pixels(line)).astype(int)
            if np.min(clear[px[:, 1], px[:, 0]]) < 0.6:
                continue
            score = int(np.sum(segment_distance(traffic, s, g) < 2.0)) if len(traffic) else 0
            if score > best_score:
                best, best_score = (s, g), score
    if best is None:
        raise ValueError(f"busiest_line: no clear start/goal pair found in scene {scene_id!r}")
    s, g = best
    heading = float(np.arctan2(g[1] - s[1], g[0] - s[0]))
    return Scenario(name=f"{scene_id}_default", scene_id=scene_id, start_s=start_s, duration_s=duration_s,
                    robot_start=(float(s[0]), float(s[1]), heading), goal=(float(g[0]), float(g[1])),
                    crowd_mode=crowd_mode, controller=controller)


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p [N, 2] to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
