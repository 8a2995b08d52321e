"""The crowd of an episode and ``make_world``: SDD agents replayed from their log, or reactive near the robot.

Every agent of the video's raw annotations (pedestrians, bikers, skaters, carts, cars, buses)
becomes a disc with a class-dependent radius, linearly interpolated from 30 fps onto the
simulation step; it appears and leaves as its track starts and ends.

* ``replay``: agents follow the log exactly; they cannot yield.
* ``reactive``: an agent follows its log until the robot's social force on it exceeds
  ``engage_accel_mps2`` (the robot is near, or approaching fast); then a social-force term
  (testbed.synthetic, Moussaïd et al. 2009) steers it: repulsion from the robot and the other
  agents, and a desired velocity = the log's velocity plus a pull back to where the log is now
  (time constant ``return_time_s``). Once the robot's force has dropped below
  ``release_accel_mps2`` and the agent is within ``rejoin_tolerance_m`` of its log, it snaps
  back onto the log. Reacting agents do not step onto non-walkable ground (they stop).

The World itself (pymunk, contacts, log) is testbed.world; this module re-exports it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from forecaster.data.annotations import RAW_FPS, RawAnnotations, load_annotations, resample
from testbed.scenario import Scenario
from testbed.scene import SYNTHETIC_SCENE_ID, Scene, load_scene, synthetic_scene
from testbed.synthetic import SocialForceCrowd, SocialForceParams, interaction, social_force_step

if TYPE_CHECKING:
    from testbed.world import World

_WORLD_EXPORTS = ("ContactEvent", "StepResult", "World", "WorldLog")

__all__ = ["AgentSnapshot", "AgentTracks", "ContactEvent", "CrowdParams", "LoggedCrowd", "StepResult", "World",
           "WorldLog", "make_world", "simulate_only", "tracks_from_annotations"]

class Crowd(Protocol):
    """What the world needs from an agent source (logged SDD crowd or synthetic social-force crowd).

    ``positions`` / ``velocities`` are float [A, 2] over every agent of the episode, NaN where an
    agent is absent now; ``ids``, ``classes``, ``radius_m`` are [A]; ``history_steps`` is how many
    simulation steps before the start ``history_prefix`` [A, history_steps, 2] covers.
    """

    ids: np.ndarray
    classes: np.ndarray
    radius_m: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    reacting: np.ndarray
    history_steps: int

    @property
    def present(self) -> np.ndarray: ...

    def history_prefix(self) -> np.ndarray: ...

    def logged(self, steps: np.ndarray) -> np.ndarray: ...

    def advance(self, robot_xy: np.ndarray, robot_radius_m: float, robot_vel: np.ndarray) -> None: ...


@dataclass(frozen=True)
class AgentSnapshot:
    """Agents present now (ascending id).

    Attributes:
        ids: int [A]; positions: float [A, 2] m; velocities: float [A, 2] m/s (over the last step);
        radii: float [A] m; classes: str [A]; reacting: bool [A] steered by social force now.
    """

    ids: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    classes: np.ndarray
    reacting: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


# Disc radii per class. Pedestrian 0.3 m is CrowdNav's human radius; the others are ours:
# about half the width of the vehicle plus some of its length, since one disc cannot cover
# a 2 m bicycle or a 4.5 m car (a disc of the half-length would block whole paths).
DEFAULT_CLASS_RADIUS_M: tuple[tuple[str, float], ...] = (
    ("Pedestrian", 0.3), ("Skater", 0.35), ("Biker", 0.5), ("Cart", 0.9), ("Car", 1.2), ("Bus", 1.8))
# Speed caps of reacting agents per class (ours, about the 99th percentile of the SDD logs:
# some tracks jump tens of metres per second where boxes switch identity, and a reacting
# agent must not chase such a jump).
DEFAULT_CLASS_MAX_SPEED_MPS: tuple[tuple[str, float], ...] = (
    ("Pedestrian", 2.5), ("Skater", 6.0), ("Biker", 8.0), ("Cart", 7.0), ("Car", 10.0), ("Bus", 10.0))


@dataclass(frozen=True)
class CrowdParams:
    """How SDD tracks become simulated agents.

    Attributes:
        class_radius_m: (class, disc radius) pairs; unknown classes get the pedestrian radius.
        class_max_speed_mps: (class, speed cap) pairs for reacting agents.
        history_s: log kept before the start, so histories at t=0 are full (7 × 0.4 s).
        future_s: log kept after the end, for logged futures near the time limit (12 × 0.4 s).
        max_gap_s: annotation gaps longer than this make the agent absent meanwhile.
        social: social-force constants (Helbing & Molnár 1995).
        engage_accel_mps2: reactive agents leave their log when the robot's force on them exceeds this
            (ours: 1% of A, so leaving the log is smooth).
        release_accel_mps2: ... and may rejoin it once the force is below this (hysteresis, ours).
        max_engage_distance_m: agents farther than this (surface gap) from the robot never react (ours).
        rejoin_tolerance_m: distance to the log position at which an agent snaps back onto it (ours).
        return_time_s: time constant of the pull back to the log (ours; 4 τ, gentle enough that the pull
            does not undo the avoidance while the robot is close).
        min_speed_cap_mps: speed cap of a reacting agent is max_speed_factor × max(log speed, this),
            and at most its class's cap.
    """

    class_radius_m: tuple[tuple[str, float], ...] = DEFAULT_CLASS_RADIUS_M
    class_max_speed_mps: tuple[tuple[str, float], ...] = DEFAULT_CLASS_MAX_SPEED_MPS
    history_s: float = 2.8
    future_s: float = 4.8
    max_gap_s: float = 1.0
    social: SocialForceParams = field(default_factory=SocialForceParams)
    engage_accel_mps2: float = 0.045
    release_accel_mps2: float = 0.02
    max_engage_distance_m: float = 10.0
    rejoin_tolerance_m: float = 0.05
    return_time_s: float = 2.0
    min_speed_cap_mps: float = 1.0

    def radius_of(self, classes: np.ndarray) -> np.ndarray:
        table = dict(self.class_radius_m)
        return np.array([table.get(str(c), table.get("Pedestrian", 0.3)) for c in classes], dtype=float)

    def max_speed_of(self, classes: np.ndarray) -> np.ndarray:
        table = dict(self.class_max_speed_mps)
        return np.array([table.get(str(c), table.get("Pedestrian", 2.5)) for c in classes], dtype=float)


@dataclass(frozen=True)
class AgentTracks:
    """Logged agent positions on the simulation grid.

    Attributes:
        ids: int [A] track ids (ascending); classes: str [A]; radius_m: float [A].
        positions_m: float [A, T, 2] metres, NaN where absent; index k is episode time
            ``(k - history_steps) * dt_s`` (the first ``history_steps`` columns precede the start).
        history_steps: grid columns before the episode start.
        dt_s: grid step (the simulation step).
    """

    ids: np.ndarray
    classes: np.ndarray
    radius_m: np.ndarray
    positions_m: np.ndarray
    history_steps: int
    dt_s: float


def history_steps_for(dt_s: float, params: CrowdParams) -> int:
    return int(math.ceil(params.history_s / dt_s - 1e-9))


def tracks_from_annotations(ann: RawAnnotations, meters_per_pixel: float, start_s: float, duration_s: float,
                            dt_s: float, params: CrowdParams = CrowdParams()) -> AgentTracks:
    """Resample every track overlapping the window (plus history and future margins) onto the step grid."""
    k0 = history_steps_for(dt_s, params)
    n_steps = int(math.ceil(duration_s / dt_s - 1e-9))
    n_future = int(math.ceil(params.future_s / dt_s - 1e-9)) + 1
    t0 = start_s - k0 * dt_s
    t1 = t0 + (k0 + n_steps + n_future) * dt_s
    frames_s = ann.frame / RAW_FPS
    keep = np.isin(ann.track_id, np.unique(ann.track_id[(frames_s >= t0 - 1.0) & (frames_s <= t1 + 1.0)]))
    sub = RawAnnotations(ann.track_id[keep], ann.frame[keep], ann.center_px[keep], ann.occluded[keep],
                         ann.generated[keep], ann.label[keep], ann.path)
    if len(sub) == 0:
        empty = np.zeros(0)
        return AgentTracks(empty.astype(int), empty.astype(str), empty, np.zeros((0, k0 + n_steps + n_future + 1, 2)), k0, dt_s)
    rs = resample(sub, dt_s, t0, t1 + 1e-6, params.max_gap_s)
    pos = rs.positions_px[:, : k0 + n_steps + n_future + 1] * meters_per_pixel
    return AgentTracks(rs.track_id.astype(int), rs.label.astype(str), params.radius_of(rs.label), pos, k0, dt_s)


class LoggedCrowd:
    """SDD agents driven by their log (``replay``) or by the log plus social force near the robot (``reactive``)."""

    def __init__(self, tracks: AgentTracks, mode: str, params: CrowdParams = CrowdParams(), scene: Scene | None = None) -> None:
        if mode not in ("replay", "reactive"):
            raise ValueError(f"crowd mode {mode!r}, expected 'replay' or 'reactive'")
        self.tracks, self.mode, self.params, self.scene = tracks, mode, params, scene
        self.ids, self.classes, self.radius_m = tracks.ids, tracks.classes, tracks.radius_m
        self.history_steps = tracks.history_steps
        self.dt_s = tracks.dt_s
        self._k = tracks.history_steps  # grid column of "now"
        p = tracks.positions_m
        self.positions = p[:, self._k].copy()
        prev = p[:, self._k - 1] if self._k > 0 else self.positions
        self.velocities = np.nan_to_num((self.positions - prev) / self.dt_s)
        self.reacting = np.zeros(len(self.ids), dtype=bool)
        self._max_speed = params.max_speed_of(self.classes)

    @property
    def present(self) -> np.ndarray:
        return np.isfinite(self.positions[:, 0])

    def history_prefix(self) -> np.ndarray:
        return self.tracks.positions_m[:, : self.history_steps]

    def logged(self, steps: np.ndarray) -> np.ndarray:
        cols = self.history_steps + np.asarray(steps, int)
        t = self.tracks.positions_m.shape[1]
        out = self.tracks.positions_m[:, np.clip(cols, 0, t - 1)].copy()
        out[:, (cols < 0) | (cols >= t)] = np.nan
        return out

    def advance(self, robot_xy: np.ndarray, robot_radius_m: float, robot_vel: np.ndarray) -> None:
        """Move to the next grid column; the robot's state is the one at the start of the step."""
        p, dt, k = self.tracks.positions_m, self.dt_s, self._k
        log_now = p[:, k]
        log_next = p[:, k + 1] if k + 1 < p.shape[1] else np.full_like(log_now, np.nan)
        nxt = log_next.copy()
        alive = self.present & np.isfinite(log_next[:, 0])
        if self.mode == "reactive" and alive.any():
            nxt = self._react(nxt, log_now, log_next, alive, np.asarray(robot_xy, float), robot_radius_m,
                              np.asarray(robot_vel, float))
        self.reacting &= alive
        both = self.present & np.isfinite(nxt[:, 0])
        self.velocities = np.where(both[:, None], (nxt - self.positions) / dt, 0.0)
        self.positions = nxt
        self._k = k + 1

    def _react(self, nxt: np.ndarray, log_now: np.ndarray, log_next: np.ndarray, alive: np.ndarray,
               robot_xy: np.ndarray, robot_radius_m: float, robot_vel: np.ndarray) -> np.ndarray:
        cp, dt = self.params, self.dt_s
        pull = np.zeros(len(self.ids))
        a = np.flatnonzero(alive)
        gap = np.linalg.norm(self.positions[a] - robot_xy, axis=1) - self.radius_m[a] - robot_radius_m
        pull[a] = np.linalg.norm(interaction(self.positions[a], self.velocities[a], self.radius_m[a], robot_xy[None],
                                             robot_vel[None], np.array([robot_radius_m]), cp.social.robot_strength_mps2,
                                             cp.social), axis=1) * (gap < cp.max_engage_distance_m)
        self.reacting = alive & (self.reacting | (pull > cp.engage_accel_mps2))
        e = np.flatnonzero(self.reacting)
        if e.size == 0:
            return nxt
        on_log = np.isfinite(log_now[e, 0])
        v_log = np.where(on_log[:, None], (log_next[e] - np.where(on_log[:, None], log_now[e], 0.0)) / dt, 0.0)
        anchor = np.where(on_log[:, None], log_now[e], log_next[e])
        v_des = v_log + (anchor - self.positions[e]) / cp.return_time_s
        cap = np.minimum(cp.social.max_speed_factor * np.maximum(np.linalg.norm(v_log, axis=1), cp.min_speed_cap_mps),
                         self._max_speed[e])
        speed = np.linalg.norm(v_des, axis=1)
        v_des = v_des * np.where(speed > cap, cap / np.maximum(speed, 1e-9), 1.0)[:, None]
        others = np.flatnonzero(self.present)
        new_p, _ = social_force_step(self.positions[e], self.velocities[e], v_des, self.radius_m[e], self.positions[others],
                                     self.velocities[others], self.radius_m[others], robot_xy, robot_vel, robot_radius_m,
                                     cap, cp.social, dt)
        if self.scene is not None:
            blocked = ~self.scene.is_walkable(new_p) & self.scene.is_walkable(self.positions[e])
            new_p[blocked] = self.positions[e][blocked]
        rejoin = (pull[e] < cp.release_accel_mps2) & (np.linalg.norm(new_p - log_next[e], axis=1) < cp.rejoin_tolerance_m)
        new_p[rejoin] = log_next[e][rejoin]
        self.reacting[e[rejoin]] = False
        nxt[e] = new_p
        return nxt


@lru_cache(maxsize=32)
def _annotations(scene_id: str, root: Path) -> RawAnnotations:
    return load_annotations(scene_id, root)


@lru_cache(maxsize=4)
def _trajnet_annotations(scene_id: str, root: Path) -> RawAnnotations:
    """TrajNet windows of one scene (both splits) as annotation-like tracks (metaId = track id, all pedestrians)."""
    from forecaster.data.trajnet import load_split

    parts = [s.select(s.scene_id == scene_id) for s in (load_split("test", root), load_split("train-full", root))]
    parts = [s for s in parts if len(s)]
    if not parts:
        raise ValueError(f"no TrajNet trajectories of scene {scene_id!r} in {root}/trajnet")
    tid = np.concatenate([np.repeat(s.meta_id, s.frames.shape[1]) for s in parts])
    frame = np.concatenate([s.frames.ravel() for s in parts])
    xy = np.concatenate([s.xy_px.reshape(-1, 2) for s in parts])
    order = np.lexsort((frame, tid))
    n = len(tid)
    return RawAnnotations(tid[order], frame[order], xy[order], np.zeros(n, bool), np.zeros(n, bool),
                          np.array(["Pedestrian"] * n), f"{root}/trajnet ({scene_id})")


def make_world(scenario: Scenario, data: str | Path | None = None, params: CrowdParams = CrowdParams()) -> "World":
    """Validate the scenario against its data and build the World (scene and annotations are cached).

    Raises ValueError (naming the scenario, field, value and what was expected) for an unknown
    scene, a time window outside the annotated part of the video (some videos, e.g. nexus_5, are
    annotated only from 16.7 s), a robot start inside an obstacle or an agent, or a goal off the
    walkable area; DataRootError when the SDD root is missing.
    """
    from testbed.world import World

    k0 = history_steps_for(scenario.dt_s, params)
    if scenario.agent_source == "synthetic":
        if scenario.scene_id != SYNTHETIC_SCENE_ID:
            raise ValueError(f"Scenario {scenario.name!r}: agent_source 'synthetic' needs scene_id {SYNTHETIC_SCENE_ID!r}, "
                             f"got {scenario.scene_id!r}")
        cfg = scenario.synthetic
        scene = synthetic_scene(cfg.plaza_size_m)
        crowd = SocialForceCrowd(cfg, scenario.crowd_mode, scenario.dt_s, scenario.seed, np.array(scenario.robot_start[:2]),
                                 np.array(scenario.goal), scenario.robot.radius_m, params.radius_of(["Pedestrian"])[0],
                                 params.social, k0, engage_accel_mps2=params.engage_accel_mps2)
        return World(scenario, scene, crowd)
    from forecaster.data.annotations import annotated_scenes
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    if scenario.scene_id == SYNTHETIC_SCENE_ID:
        raise ValueError(f"Scenario {scenario.name!r}: scene_id 'synthetic' has no logged agents; expected "
                         f"agent_source='synthetic', got {scenario.agent_source!r}")
    if scenario.agent_source == "annotations":
        known = annotated_scenes(root)
        if scenario.scene_id not in known:
            raise ValueError(f"Scenario {scenario.name!r}: scene_id {scenario.scene_id!r} has no raw annotations under "
                             f"{root}/annotations; expected one of: {', '.join(known + [SYNTHETIC_SCENE_ID])}")
        ann = _annotations(scenario.scene_id, root)
    else:
        ann = _trajnet_annotations(scenario.scene_id, root)
    first_s, last_s = float(ann.frame.min()) / RAW_FPS, float(ann.frame.max()) / RAW_FPS
    end_s = scenario.start_s + scenario.duration_s
    if scenario.start_s < first_s - 1e-9:
        raise ValueError(f"Scenario {scenario.name!r}: start_s = {scenario.start_s} s is before the first annotated frame of "
                         f"{scenario.scene_id} ({first_s:.2f} s); expected {first_s:.2f} <= start_s")
    if end_s > last_s + 1e-9:
        raise ValueError(f"Scenario {scenario.name!r}: start_s + duration_s = {scenario.start_s} + {scenario.duration_s} = "
                         f"{end_s:.2f} s is beyond the last annotated frame of {scenario.scene_id} ({last_s:.2f} s); "
                         f"expected start_s + duration_s <= {last_s:.2f}")
    scene = load_scene(scenario.scene_id, root)
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, scenario.start_s, scenario.duration_s, scenario.dt_s, params)
    return World(scenario, scene, LoggedCrowd(tracks, scenario.crowd_mode, params, scene))


def standing_point(scene: Scene, tracks: AgentTracks, clearance_m: float = 1.0) -> tuple[float, float]:
    """A walkable point at least ``clearance_m`` from obstacles and 1 m clear of every agent at the start."""
    from testbed.scene import free_points

    pts = free_points(scene, clearance_m)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    if len(at0):
        gap = np.linalg.norm(pts[:, None] - at0[None], axis=2).min(axis=1)
        pts = pts[gap > 1.0 + tracks.radius_m.max(initial=0.3)]
    if len(pts) == 0:
        raise ValueError(f"scene {scene.scene_id!r}: no walkable point {clearance_m} m clear of obstacles and agents")
    return float(pts[0, 0]), float(pts[0, 1])


def simulate_only(scene_id: str, start_s: float = 0.0, duration_s: float | None = None, data: str | Path | None = None,
                  crowd_mode: str = "replay", dt_s: float = 0.1) -> dict:
    """Simulation speed with every logged agent and no controller (robot standing still on walkable ground).

    ``start_s`` before the first annotated frame starts there instead; ``duration_s`` None runs
    to the end of the annotations. Returns steps, wall time (loading excluded), steps/s, the
    real-time factor and the wall time a 60 s episode would take.
    """
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    t_load = time.perf_counter()
    ann = _annotations(scene_id, root) if scene_id != SYNTHETIC_SCENE_ID else None
    if ann is None:
        raise ValueError(f"simulate_only needs an SDD scene with annotations, got {scene_id!r}")
    start_s = max(float(start_s), float(ann.frame.min()) / RAW_FPS)
    last_s = float(ann.frame.max()) / RAW_FPS
    duration = (last_s - start_s) if duration_s is None else duration_s
    scene = load_scene(scene_id, root)
    params = CrowdParams()
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, start_s, duration, dt_s, params)
    xy = standing_point(scene, tracks)
    sc = Scenario(name=f"sim_only_{scene_id}", scene_id=scene_id, start_s=start_s, duration_s=duration,
                  robot_start=(xy[0], xy[1], 0.0), goal=xy, crowd_mode=crowd_mode, dt_s=dt_s)
    world = make_world(sc, root, params)
    setup_s = time.perf_counter() - t_load
    counts = []
    t0 = time.perf_counter()
    while not world.done:
        world.step(0.0, 0.0)
        counts.append(int(world.crowd.present.sum()))
    wall = time.perf_counter() - t0
    steps = world.step_index
    return {"scene_id": scene_id, "start_s": start_s, "duration_s": round(duration, 3), "dt_s": dt_s, "crowd_mode": crowd_mode,
            "steps": steps, "wall_s": wall, "setup_s": setup_s, "steps_per_s": steps / wall if wall > 0 else math.inf,
            "realtime_factor": steps * dt_s / wall if wall > 0 else math.inf,
            "wall_s_per_60s_episode": wall / max(steps, 1) * (60.0 / dt_s),
            "agents_mean": float(np.mean(counts)) if counts else 0.0, "agents_max": max(counts, default=0),
            "contacts": sum(1 for c in world.log.contacts if c["phase"] == "onset")}


def __getattr__(name: str) -> Any:
    """Re-export the World API (testbed.world imports this module, so it is loaded lazily)."""
    if name in _WORLD_EXPORTS:
        import testbed.world

        return getattr(testbed.world, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
