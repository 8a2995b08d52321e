"""The encounter rule (testbed/runs/encounters.py) on constructed scenes with analytic answers, and on a
recorded episode (the recorder keeps agents near the start-goal segment, so the rule sees them)."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.runs.encounters import CRUISE_SPEED_MPS, classify, encounters, find_encounters
from testbed.world.recorder import RecorderConfig

T = np.arange(0, 12.01, 0.1)  # 12 s at 0.1 s
START, GOAL = np.array([0.0, 0.0]), np.array([10.0, 0.0])  # nominal robot: x = t (1 m/s), there at t = 10 s


def _detect(tracks: list[np.ndarray], classes=None) -> list:
    xy = np.stack(tracks, axis=1) if tracks else np.zeros((len(T), 0, 2))
    n = xy.shape[1]
    return find_encounters(T, START, GOAL, CRUISE_SPEED_MPS, 0.3, np.arange(n), np.array(classes or ["Pedestrian"] * n),
                           np.full(n, 0.3), xy)


def test_head_on_crossing_overtaking_and_empty():
    head_on = np.c_[12.0 - 1.2 * T, np.zeros_like(T)]          # meets the robot (x = t) at t = 5.45 s
    crossing = np.c_[np.full_like(T, 6.0), -6.0 + 1.0 * T]     # walks down x = 6, robot there at t = 6
    far = np.c_[np.full_like(T, 6.0), 5.0 + 0 * T]             # stands 5 m off the path: no encounter
    found = _detect([head_on, crossing, far], ["Biker", "Pedestrian", "Pedestrian"])
    assert [(e.agent_id, e.type, e.agent_class) for e in found] == [(0, "head-on", "Biker"), (1, "crossing", "Pedestrian")]
    assert found[0].time_s == pytest.approx(12.0 / 2.2, abs=0.1)
    assert found[1].time_s == pytest.approx(6.0, abs=0.1) and found[1].distance_m == pytest.approx(-0.6, abs=0.05)
    assert _detect([]) == []  # an empty scene
    behind = np.c_[-3.0 + 1.5 * T, np.full_like(T, 0.5)]       # same direction, faster: overtakes at t = 6 s
    assert [e.type for e in _detect([behind])] == ["overtaking"]
    stand = np.c_[np.full_like(T, 4.0), np.full_like(T, 0.8)]
    assert [e.type for e in _detect([stand])] == ["stationary"]


def test_an_agent_met_only_after_the_nominal_arrival_is_no_encounter():
    late = np.c_[np.full_like(T, 10.0), 13.0 - 1.0 * T]  # at the goal point at t = 13 s; 3 m away at arrival (10 s)
    assert _detect([late]) == []


def test_classify_by_relative_heading():
    u = np.array([1.0, 0.0])
    assert classify(np.array([1.0, 0.3]), u) == "overtaking"
    assert classify(np.array([-1.0, 0.2]), u) == "head-on"
    assert classify(np.array([0.2, 1.0]), u) == "crossing"


def test_recorded_episode_keeps_path_agents_and_finds_the_encounter(scripted_world, walker):
    """A robot driving away from the path still records the agent crossing the nominal path (path band),
    and ``encounters(rec)`` is a pure function of the record."""
    from testbed.runs.record import EpisodeRecord

    w = walker(start=(11.0, 4.0), velocity=(0.0, 1.0))  # crosses y = 10 at t = 6 s, x = 11: the nominal robot is at x = 11
    world = scripted_world([w], robot_start=(5.0, 10.0, 0.0), goal=(15.0, 10.0), duration_s=8.0)
    world.recorder.config = RecorderConfig(radius_m=0.5)  # the actual robot sees nobody: only the path band records
    for _ in range(world.num_steps):
        world.step(0.0, 0.0)  # the robot stands still; the nominal one drives
    rec = world.recorder
    arrays = rec.arrays()
    assert arrays["agent_xy"].shape[1] == 1
    record = EpisodeRecord(key="t/s/fc/c/seed0", meta={}, status="ok", goal=(15.0, 10.0), times_s=rec.times_s,
                           robot=rec.robot, arrays=arrays)
    found = encounters(record)
    assert [(e.agent_id, e.type) for e in found] == [(100, "crossing")]
    assert found[0].time_s == pytest.approx(6.0, abs=0.15)
