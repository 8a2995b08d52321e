"""Timeout forensics (testbed/runs/arrival.py): the wait-and-go robot on the straight line, on analytic cases whose
arrival time is known, and on a real SDD crossing, where its speed profile is driven through the world and must
arrive when the forensics say, without an at-fault contact."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from testbed.models_for_tests import StandStill
from testbed.runs.arrival import line_arrival, turn_time_s
from testbed.runs.cases import Case, _scenario, case_record, plaza_scene, polyline_track
from testbed.runs.episode import run_episode
from testbed.runs.metrics import METRICS, goal_step
from testbed.scenario.loader import load_scenarios
from testbed.scenario.spec import RobotLimits

ROOT = Path(__file__).resolve().parents[2]


class _Profile:
    """Drives a speed profile straight ahead from step ``go`` on."""

    name = "profile"

    def __init__(self, speeds: tuple[float, ...], go: int = 0):
        self.speeds, self.go, self.k = speeds, go, 0

    def reset(self, scenario, scene) -> None:
        self.k = 0

    def act(self, observation, forecast) -> tuple[float, float]:
        i, self.k = self.k - self.go, self.k + 1
        return (self.speeds[i] if 0 <= i < len(self.speeds) else 0.0), 0.0


def _free_steps(need_m: float, dv: float = 0.15, dt: float = 0.1, levels: int = 8) -> int:
    """Steps to cover ``need_m`` from rest: speeds dv, 2 dv, ..., then the top speed (the world's step model)."""
    ramp = dv * dt * levels * (levels + 1) / 2
    return levels + math.ceil((need_m - ramp) / (levels * dv * dt) - 1e-9)


def _line_case(truth, heading: float = 0.0, duration_s: float = 20.0) -> Case:
    return Case("line", plaza_scene(), _scenario((2.0, 10.0, heading), (18.0, 10.0)), truth, prediction="cv",
                duration_s=duration_s)


def test_an_empty_line_is_driven_at_top_speed_after_the_ramp():
    rec = case_record(_line_case([]), StandStill())
    need = 16.0 - rec.goal_tolerance_m
    got = line_arrival(rec)
    assert METRICS["timeout"](rec) == 1.0
    assert got.arrival_s == pytest.approx(0.1 * _free_steps(need))  # 15.8 m: 8 ramp steps + 128 at 1.2 m/s
    assert got.speeds_mps[:8] == pytest.approx([0.15 * i for i in range(1, 9)]) and max(got.speeds_mps) == pytest.approx(1.2)
    assert METRICS["avoidable_timeout"](rec) == 1.0
    slower = line_arrival(rec, speed_mps=1.0)  # a robot cruising at 1.0 m/s: 7 levels of 1/7 m/s
    assert slower.arrival_s == pytest.approx(0.1 * _free_steps(need, dv=1.0 / 7, levels=7))


def test_a_robot_facing_away_turns_on_the_spot_first():
    rec = case_record(_line_case([], heading=math.pi), StandStill())
    turn = turn_time_s(math.pi, RobotLimits())  # π / 1.5 + 1.5 / 4 = 2.47 s, rest to rest
    assert turn == pytest.approx(math.pi / 1.5 + 1.5 / 4.0)
    got = line_arrival(rec)
    assert got.go_step == math.ceil(turn / 0.1)
    assert got.arrival_s == pytest.approx(0.1 * (got.go_step + _free_steps(16.0 - rec.goal_tolerance_m)))


def _standing_walker(leave_s: float):
    """Stands on the line at x = 10 m, then walks off it sideways at 1.5 m/s from ``leave_s`` on."""
    return lambda t: np.array([10.0, 10.0 + 1.5 * max(0.0, t - leave_s)])


def test_a_walker_standing_on_the_line_makes_the_robot_wait_until_it_leaves():
    rec = case_record(_line_case([_standing_walker(8.0)]), StandStill())
    got = line_arrival(rec)
    # the robot's centre must stay 0.6 m short of x = 10 until the walker is 0.6 m off the line (8.4 s); from
    # there it needs (17.8 - 9.4) / 1.2 = 7.0 s at top speed, and at most 0.8 s more to get up to it
    assert 8.0 + 8.4 / 1.2 - 0.1 <= got.arrival_s <= 8.4 + 8.4 / 1.2 + 0.8 + 0.1
    assert min(got.speeds_mps) == 0.0  # it waited
    never = case_record(_line_case([_standing_walker(1e9)]), StandStill())
    assert not line_arrival(never).arrives and METRICS["avoidable_timeout"](never) == 0.0
    assert METRICS["timeout"](never) == 1.0


def test_a_wider_clearance_keeps_the_robot_off_a_walker_beside_the_line():
    beside = lambda t: np.array([10.0, 10.75])  # surface gap 0.15 m to a robot on the line
    rec = case_record(_line_case([beside]), StandStill())
    assert line_arrival(rec).arrives
    assert not line_arrival(rec, clearance_m=0.2).arrives


def test_an_episode_that_arrived_is_no_timeout_to_explain():
    rec = case_record(_line_case([]), _Profile(line_arrival(case_record(_line_case([]), StandStill())).speeds_mps))
    assert METRICS["timeout"](rec) == 0.0 and METRICS["avoidable_timeout"](rec) == 0.0


def test_the_wait_and_go_profile_driven_through_the_world_on_sdd_arrives_without_fault(sdd_root):
    # deathCircle_4's crossing 3 (a non-test video): bikers cross the straight line; the robot faces the goal
    name = "deathCircle_4_003_crossing"
    (sc,) = [s for s in load_scenarios(ROOT / "scenarios" / "sdd_crossings.py", data=str(sdd_root), scenes=["deathCircle_4"],
                                       episodes=4) if s.name == name]
    x, y, _ = sc.robot_start
    sc = replace(sc, robot_start=(x, y, math.atan2(sc.goal[1] - y, sc.goal[0] - x)))
    parked = run_episode(sc, None, StandStill(), data=str(sdd_root))
    got = line_arrival(parked)
    free = 0.1 * _free_steps(float(np.hypot(sc.goal[0] - x, sc.goal[1] - y)) - sc.goal_tolerance_m)
    assert got.arrives and got.go_step == 0
    assert got.arrival_s > free + 0.5  # the crowd makes it wait
    driven = run_episode(sc, None, _Profile(got.speeds_mps), data=str(sdd_root))
    assert driven.status == "ok", driven.reason
    assert driven.times_s[goal_step(driven)] == pytest.approx(got.arrival_s)
    assert METRICS["at_fault"](driven) == 0.0
    straight = run_episode(sc, None, _Profile((1.2,) * 400), data=str(sdd_root))  # not waiting: at fault
    assert METRICS["at_fault"](straight) == 1.0


def test_a_robot_that_must_not_be_touched_at_rest_cannot_let_a_head_on_walker_pass_through_it():
    walker = polyline_track(np.array([[17.0, 10.0], [-20.0, 10.0]]), 1.0)  # walks the whole line, head-on
    rec = case_record(_line_case([walker]), StandStill())
    free = 0.1 * _free_steps(16.0 - rec.goal_tolerance_m)
    lenient = line_arrival(rec)
    # it stops where they meet and is walked through at rest (1.2 m of overlap at 1 m/s), then drives on: the
    # free-line time plus the 1.2 s, plus at most a ramp down and up (0.8 s each)
    assert free + 1.2 - 0.1 <= lenient.arrival_s <= free + 1.2 + 1.6 + 0.1
    assert 0.0 in lenient.speeds_mps
    # every point of the line is walked over, so a robot that may not be touched even at rest never gets through
    assert not line_arrival(rec, touch_at_rest=False).arrives


def test_the_episode_browser_says_which_timeouts_were_avoidable():
    from testbed.runs.html_report import episode_rows

    open_line = case_record(_line_case([]), StandStill())
    blocked = case_record(_line_case([_standing_walker(1e9)]), StandStill())
    rows = {r["key"]: r for r in episode_rows([replace(open_line, key="open"), replace(blocked, key="blocked")])}
    assert rows["open"]["outcome"] == rows["blocked"]["outcome"] == "timeout"
    assert rows["open"]["avoidable"] == "yes" and rows["blocked"]["avoidable"] == "no"


def test_a_robot_asked_to_drive_at_no_speed_is_told_so():
    rec = case_record(_line_case([]), StandStill())
    with pytest.raises(ValueError, match=r"speed_mps = 0.0 .* must be positive"):
        line_arrival(rec, speed_mps=0.0)
    with pytest.raises(ValueError, match=r"clearance_m = -0.1 at least 0"):
        line_arrival(rec, clearance_m=-0.1)
