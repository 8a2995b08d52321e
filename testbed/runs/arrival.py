"""Timeout forensics: could a robot have arrived in time?

A timeout mixes two things, as at-fault contacts did before the contact forensics (``testbed.runs.forensics``):
a crowd that kept the way shut, and a controller that was slower than it had to be. ``line_arrival`` answers one
question, as a pure function of the :class:`EpisodeRecord`, with the logged future known (hindsight, as the contact
forensics judge "avoidable"):

    what is the earliest time a robot that **only drives along the straight start-goal line, waiting and going**,
    within its limits, reaches the goal tolerance without ever overlapping a recorded agent while it moves faster
    than 0.1 m/s (the world's at-fault speed)?

Standing still while an agent walks into it is allowed: a contact at rest is not the robot's fault (passive safety,
as in the contact forensics). The robot first turns on the spot to face the goal (rest to rest at ω_max, α_max). A
timeout is **avoidable** (``avoidable_timeout``) if that robot arrives before the record ends. If it cannot, the
line was shut too long for any robot that keeps to it; one that left the line might still have made it, so "not
avoidable" is no proof that no controller could, only that waiting on the straight line could not.

The model is the world's (``testbed.world.robot``): a step's command is reached at once within ``accel_max × dt``
of the last speed and held for the step, so the robot advances ``v × dt``. Speeds are multiples of
``dv = v_top / ceil(v_top / (accel_max × dt))`` (0.15 m/s at the defaults: nine levels up to 1.2 m/s), positions
multiples of ``dv × dt``, and the reachable (position, speed) states are propagated exactly, step by step; a moving
state is dropped where the robot's disc overlaps an agent's at the step's end (the world's contact test).
``speed_mps`` and ``clearance_m`` ask the same question of a slower or more careful robot (a controller's own
cruise speed and margin), ``touch_at_rest=False`` of one that must not be touched even at rest (a robot that
stands in a cycle lane is not at fault when a biker hits it, but a controller may still get out of the way).

Data it relies on. The record keeps the agents within 20 m of the actual robot and 5 m of the start-goal line; a
robot on the line meets only agents within a metre or so of it, so these are complete unless the actual robot
strayed far from the line. The placement of ``scenarios/sdd_crossings.py`` keeps the straight line clear of
obstacles (``testbed.placement``); static obstacles are not checked here, so for a scenario whose straight line
crosses one the answer is optimistic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed.runs.forensics import robot_limits
from testbed.runs.record import EpisodeRecord, load_arrays, once_per_record
from testbed.scenario.spec import RobotLimits
from testbed.world.contacts import AT_FAULT_SPEED_MPS

__all__ = ["LineArrival", "line_arrival", "line_robot_arrives", "turn_time_s"]

_ARRIVES: dict[int, bool] = {}  # id(record) -> line_robot_arrives, dropped when the record is collected


@dataclass(frozen=True)
class LineArrival:
    """The wait-and-go robot's best run on the straight line.

    Attributes:
        arrival_s: episode time it is first within the goal tolerance (inf: not before the record ends).
        go_step: the record step at which it has turned to face the goal and may drive.
        speeds_mps: its speed command at each step from ``go_step`` to arrival (empty if it never arrives).
    """

    arrival_s: float
    go_step: int
    speeds_mps: tuple[float, ...] = ()

    @property
    def arrives(self) -> bool:
        return math.isfinite(self.arrival_s)


def turn_time_s(angle_rad: float, limits: RobotLimits) -> float:
    """Least time to turn on the spot by ``angle_rad``, from rest to rest, within ω_max and α_max."""
    a, w, alpha = abs(angle_rad), limits.omega_max_radps, limits.alpha_max_radps2
    return 2 * math.sqrt(a / alpha) if a <= w * w / alpha else a / w + w / alpha


def line_arrival(rec: EpisodeRecord, limits: RobotLimits | None = None, clearance_m: float = 0.0,
                 speed_mps: float | None = None, touch_at_rest: bool = True) -> LineArrival:
    """The earliest arrival of a wait-and-go robot on the straight start-goal line that never comes within
    ``clearance_m`` (surface to surface) of a recorded agent while it moves (nor at rest, with
    ``touch_at_rest=False``), at most at ``speed_mps`` (default: the robot's v_max), with the speed profile that
    achieves it."""
    limits = limits or robot_limits(rec)
    dt = float(rec.dt_s)
    times = np.asarray(rec.times_s, float)
    start = np.asarray(rec.robot_array()[0], float)
    goal = np.asarray(rec.goal, float)
    length = float(np.linalg.norm(goal - start[:2]))
    need = length - float(rec.goal_tolerance_m)
    if need <= 0:
        return LineArrival(float(times[0]), 0)
    direction = (goal - start[:2]) / length
    heading_error = abs(math.remainder(math.atan2(direction[1], direction[0]) - float(start[2]), math.tau))
    go = int(math.ceil(turn_time_s(heading_error, limits) / dt - 1e-9))
    top = limits.v_max_mps if speed_mps is None else min(float(speed_mps), limits.v_max_mps)
    if not top > 0 or not clearance_m >= 0:
        raise ValueError(f"line_arrival: speed_mps = {speed_mps} (capped at v_max {limits.v_max_mps}) must be positive "
                         f"and clearance_m = {clearance_m} at least 0")
    levels = max(1, int(math.ceil(top / (limits.accel_max_mps2 * dt) - 1e-9)))
    dv = top / levels
    cell = dv * dt  # speed level j advances j cells in a step
    n_cells = int(math.ceil(need / cell - 1e-9)) + 1  # the last cell stands for "within the goal tolerance"
    arrays = load_arrays(rec)
    agents = np.asarray(arrays["agent_xy"], float)  # [K, J, 2], NaN where unrecorded
    reach = float(rec.robot_radius_m) + float(clearance_m) + np.asarray(arrays["agent_radius_m"], float)
    line = start[:2] + np.minimum(np.arange(n_cells) * cell, need)[:, None] * direction
    moving = (np.arange(levels + 1) * dv > AT_FAULT_SPEED_MPS) | (not touch_at_rest)
    reachable = np.zeros((levels + 1, n_cells), bool)  # [speed level, cell] after the step
    reachable[0, 0] = True
    history = []
    for k in range(go, min(len(agents), len(times)) - 1):
        nxt = np.zeros_like(reachable)
        for i in np.flatnonzero(reachable.any(axis=1)):
            for j in range(max(i - 1, 0), min(i + 1, levels) + 1):
                nxt[j, j:] |= reachable[i, : n_cells - j] if j else reachable[i]
                if j:
                    nxt[j, -1] |= reachable[i, n_cells - j :].any()  # past the tolerance: still arrived
        nxt[moving] &= ~_blocked(line, agents[k + 1], reach)
        history.append(reachable)
        reachable = nxt
        if reachable[:, -1].any():
            return LineArrival(float(times[k + 1]), go, _profile(history, reachable, dv))
    return LineArrival(math.inf, go)


def line_robot_arrives(rec: EpisodeRecord) -> bool:
    """Whether the default line robot (the robot's limits, no clearance, contacts at rest allowed) arrives: the
    metric ``avoidable_timeout``'s question, computed once per record (the report's table, its paired tests and
    the episode browser all ask it)."""
    return once_per_record(_ARRIVES, rec, lambda r: line_arrival(r).arrives)


def _profile(history: list[np.ndarray], final: np.ndarray, dv: float) -> tuple[float, ...]:
    """The speeds of one run that ends in ``final``'s goal cell, traced back through the earlier states."""
    levels, n_cells = final.shape
    j = int(np.flatnonzero(final[:, -1])[0])
    c = n_cells - 1
    speeds = []
    for before in reversed(history):
        speeds.append(j * dv)
        prev = None
        for i in range(max(j - 1, 0), min(j + 1, levels - 1) + 1):
            cells = range(max(c - j, 0), c + 1) if c == n_cells - 1 else (c - j,)  # the goal cell gathers overshoots
            hit = next((x for x in cells if x >= 0 and before[i, x]), None)
            if hit is not None:
                prev = (i, hit)
                break
        j, c = prev
    return tuple(reversed(speeds))


def _blocked(line: np.ndarray, agents: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """[S] line cells where the robot's disc overlaps a recorded agent's at this step."""
    seen = np.isfinite(agents).all(axis=1)
    if not seen.any():
        return np.zeros(len(line), bool)
    d = np.linalg.norm(line[:, None, :] - agents[None, seen], axis=2)
    return (d < reach[None, seen]).any(axis=1)
