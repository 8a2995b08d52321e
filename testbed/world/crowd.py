"""The crowd of an episode: SDD agents replayed from their log, or reactive near the robot.

Every agent of the video's raw annotations (pedestrians, bikers, skaters, carts, cars, buses)
becomes a disc with a class-dependent radius, linearly interpolated from 30 fps onto the
simulation step; it appears and leaves as its track starts and ends.

* ``replay``: agents follow the log exactly; they cannot yield.
* ``reactive``: an agent follows its log until the robot's social force on it exceeds
  ``engage_accel_mps2`` (the robot is near, or approaching fast); then a social-force term
  (testbed.world.social_force, Moussaïd et al. 2009) steers it: repulsion from the robot and the other
  agents, and a desired velocity = the log's velocity plus a pull back to where the log is now
  (time constant ``return_time_s``). Once the robot's force has dropped below
  ``release_accel_mps2`` and the agent is within ``rejoin_tolerance_m`` of its log, it snaps
  back onto the log. Reacting agents do not step onto non-walkable ground (they stop).

The World itself (pymunk, contacts) is testbed.world.physics; agent sources (testbed.world.sources) build crowds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from forecaster.constants import RAW_FPS
from forecaster.data.annotations import RawAnnotations, resample
from testbed.world.scene import Scene
from testbed.world.social_force import SocialForceParams, interaction, social_force_step

__all__ = ["AgentSnapshot", "AgentTracks", "Crowd", "CrowdParams", "LoggedCrowd", "history_steps_for", "tracks_from_annotations"]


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
        max_gap_speed_mps: ... and so do gaps whose straight bridge would be faster than this (a lost box the
            annotation tool moved across the image; faster than any class's cap, ``class_max_speed_mps``).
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
    max_gap_speed_mps: float = 15.0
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
    rs = resample(sub, dt_s, t0, t1 + 1e-6, params.max_gap_s, params.max_gap_speed_mps / meters_per_pixel)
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
