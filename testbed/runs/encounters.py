"""Encounters: which logged agents an episode puts in the robot's way, by one documented rule.

The rule (DESIGN.md, "Encounters"), a pure function of the EpisodeRecord and its arrays sidecar:

* **Nominal path**: the robot driving the *straight line* from its recorded start (row 0 of
  ``rec.robot``) to ``rec.goal`` at the cruise speed ``CRUISE_SPEED_MPS`` (1.0 m/s, the MPC's
  default reference speed; capped at the scenario's ``v_max_mps``), from t = 0 until it would
  arrive; agents and obstacles are ignored. It is a property of the scenario, not of the
  forecaster or controller, so in a replayed crowd every forecaster has the same encounters.
* **Encounter**: a recorded agent whose surface distance (centre distance minus both radii) to
  the nominal robot at the same recorded time falls to ``ENCOUNTER_DISTANCE_M`` (1 m) or less
  while the nominal robot is still on its way.
* **Type**, from the agent's heading at its closest approach (finite difference of its
  recorded positions over ±``HEADING_WINDOW_S``) relative to the nominal heading: ``overtaking``
  (same direction, within 45°), ``head-on`` (within 45° of opposite), ``crossing`` (otherwise),
  or ``stationary`` (agent slower than ``MOVING_SPEED_MPS``: no heading to compare).
* **Class**: the agent's SDD class (Pedestrian, Biker, Skater, Cart, Car, Bus).

The recorder keeps every agent within ``PATH_BAND_M`` of the start-goal segment (besides those
within 20 m of the actual robot), so the rule sees the agents near the nominal path even when
the actual robot is far from it (testbed/world/recorder.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.runs.record import EpisodeRecord, load_arrays

CRUISE_SPEED_MPS = 1.0
ENCOUNTER_DISTANCE_M = 1.0
MOVING_SPEED_MPS = 0.3
HEADING_WINDOW_S = 0.5
SAME_DIRECTION_RAD = np.pi / 4
TYPES = ("crossing", "head-on", "overtaking", "stationary")


@dataclass(frozen=True)
class Encounter:
    """One agent the nominal path meets. Attributes: agent_id, agent_class, type (one of ``TYPES``),
    time_s (episode time of the closest approach), distance_m (surface distance then, ≤ 1 m)."""

    agent_id: int
    agent_class: str
    type: str
    time_s: float
    distance_m: float


def cruise_speed(rec: EpisodeRecord) -> float:
    """The nominal path's speed: ``CRUISE_SPEED_MPS`` capped at the scenario's robot speed limit."""
    v_max = rec.meta.get("scenario", {}).get("robot", {}).get("v_max_mps", CRUISE_SPEED_MPS)
    return float(min(CRUISE_SPEED_MPS, v_max))


def nominal_path(start_xy: np.ndarray, goal_xy: np.ndarray, times_s: np.ndarray, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions [T, 2] of the straight-line robot at ``times_s``, and a bool [T]: still on its way."""
    start, goal = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    length = float(np.linalg.norm(goal - start))
    u = (goal - start) / max(length, 1e-9)
    s = np.minimum(np.asarray(times_s, float) * speed_mps, length)
    return start + s[:, None] * u, np.asarray(times_s, float) * speed_mps <= length + 1e-9


def classify(agent_heading: np.ndarray, robot_heading: np.ndarray) -> str:
    """``overtaking`` / ``head-on`` / ``crossing`` from two direction vectors."""
    c = float(np.dot(agent_heading, robot_heading) / max(np.linalg.norm(agent_heading) * np.linalg.norm(robot_heading), 1e-12))
    angle = float(np.arccos(np.clip(c, -1.0, 1.0)))
    if angle <= SAME_DIRECTION_RAD:
        return "overtaking"
    if angle >= np.pi - SAME_DIRECTION_RAD:
        return "head-on"
    return "crossing"


def find_encounters(times_s: np.ndarray, start_xy: np.ndarray, goal_xy: np.ndarray, speed_mps: float,
                    robot_radius_m: float, agent_ids: np.ndarray, agent_classes: np.ndarray, agent_radius_m: np.ndarray,
                    agent_xy: np.ndarray) -> list[Encounter]:
    """The rule on plain arrays (``agent_xy`` [T, A, 2], NaN where not recorded); sorted by time."""
    times_s = np.asarray(times_s, float)
    xy = np.asarray(agent_xy, float)
    if xy.ndim != 3 or xy.shape[1] == 0:
        return []
    nominal, on_way = nominal_path(start_xy, goal_xy, times_s, speed_mps)
    gap = np.linalg.norm(xy - nominal[:, None], axis=2) - np.asarray(agent_radius_m, float)[None] - robot_radius_m
    gap = np.where(on_way[:, None] & np.isfinite(gap), gap, np.inf)
    direction = np.asarray(goal_xy, float) - np.asarray(start_xy, float)
    dt = float(np.median(np.diff(times_s))) if len(times_s) > 1 else 0.1
    half = max(1, int(round(HEADING_WINDOW_S / dt)))
    out = []
    for j in np.flatnonzero(gap.min(axis=0) <= ENCOUNTER_DISTANCE_M):
        t = int(np.argmin(gap[:, j]))
        out.append(Encounter(int(agent_ids[j]), str(agent_classes[j]), _type(xy[:, j], t, half, dt, direction),
                             float(times_s[t]), float(gap[t, j])))
    return sorted(out, key=lambda e: (e.time_s, e.agent_id))


def _type(track: np.ndarray, t: int, half: int, dt: float, robot_direction: np.ndarray) -> str:
    """Type from the agent's velocity around step ``t`` (the recorded samples nearest to ±half steps)."""
    ok = np.flatnonzero(np.isfinite(track).all(axis=1))
    lo, hi = ok[ok >= t - half], ok[ok <= t + half]
    if len(lo) == 0 or len(hi) == 0 or hi[-1] <= lo[0]:
        return "stationary"
    a, b = int(lo[0]), int(hi[-1])
    v = (track[b] - track[a]) / ((b - a) * dt)
    if np.linalg.norm(v) < MOVING_SPEED_MPS:
        return "stationary"
    return classify(v, robot_direction)


def encounters(rec: EpisodeRecord) -> list[Encounter]:
    """The encounters of a recorded episode (empty for a failed one or one without recorded agents)."""
    if not rec.ok or not rec.robot:
        return []
    try:
        arr = load_arrays(rec)
    except FileNotFoundError:
        return []
    robot = rec.robot_array()
    return find_encounters(np.asarray(rec.times_s, float) - rec.times_s[0], robot[0, :2], np.asarray(rec.goal, float),
                           cruise_speed(rec), rec.robot_radius_m, arr["agent_ids"], arr["agent_classes"],
                           arr["agent_radius_m"], arr["agent_xy"])
