"""Contact forensics on analytic cases: a provably unavoidable and a provably avoidable at-fault contact,
the classifier's agreement, whether the forecast showed an avoidable one in time (foreseen), the metrics, and the
vectorised roll-out against the world's robot model."""

from dataclasses import replace

import numpy as np
import pytest

from testbed.control.rollout import rollout
from testbed.control.straight import StraightController
from testbed.runs.cases import case_record, spawn_on_robot_case, visible_head_on_case
from testbed.runs.forensics import classify_contacts
from testbed.runs.metrics import METRICS
from testbed.scenario.spec import RobotLimits
from testbed.world.robot import RobotState, clip_command, step_unicycle


def _blind():  # never stops for agents: every contact it has is at fault
    return StraightController(stop_radius_m=0.0)


def test_spawned_fast_agent_is_unavoidable():
    rec = case_record(spawn_on_robot_case(), _blind())
    (f,) = classify_contacts(rec)
    assert f.contact.at_fault and not f.avoidable and f.manoeuvre == ""
    assert f.first_seen_s == pytest.approx(1.0)
    assert f.distance_at_first_sight_m - 0.6 == pytest.approx(0.5, abs=0.02)  # surface distance 0.5 m
    assert f.partner_speed_mps == pytest.approx(8.0, abs=0.1)
    assert METRICS["at_fault"](rec) == 1.0 and METRICS["avoidable_at_fault"](rec) == 0.0


def test_visible_head_on_pedestrian_is_avoidable_by_braking():
    rec = case_record(visible_head_on_case(), _blind())
    (f,) = classify_contacts(rec)
    assert f.contact.at_fault and f.avoidable and f.manoeuvre.startswith("brake")
    assert f.first_seen_s == 0.0 and f.distance_at_first_sight_m == pytest.approx(10.0, abs=0.01)
    assert METRICS["avoidable_at_fault"](rec) == 1.0 and METRICS["avoidable_at_fault_collisions"](rec) == 1.0


def test_a_head_on_walker_a_constant_velocity_forecast_showed_is_foreseen():
    rec = case_record(visible_head_on_case(), _blind())  # forecasts: constant velocity from the truth, exact here
    (f,) = classify_contacts(rec)
    assert f.avoidable and f.foreseen and f.first_seen_s <= f.foreseen_s <= f.last_avoidable_s
    assert METRICS["foreseen_at_fault"](rec) == 1.0 and METRICS["unforeseen_at_fault"](rec) == 0.0


def test_the_same_walker_forecast_to_stand_still_is_avoidable_but_unforeseen():
    # a still forecast puts the walker where it stood; the robot meets it metres before that point
    rec = case_record(replace(visible_head_on_case(), prediction="static"), _blind())
    (f,) = classify_contacts(rec)
    assert f.avoidable and not f.foreseen and np.isnan(f.foreseen_s)
    assert METRICS["foreseen_at_fault"](rec) == 0.0 and METRICS["unforeseen_at_fault"](rec) == 1.0


def test_an_unavoidable_contact_is_neither_foreseen_nor_unforeseen():
    rec = case_record(spawn_on_robot_case(), _blind())
    (f,) = classify_contacts(rec)
    assert not f.avoidable and not f.foreseen
    assert METRICS["foreseen_at_fault"](rec) == 0.0 and METRICS["unforeseen_at_fault"](rec) == 0.0


def test_a_robot_that_stops_has_no_at_fault_contact_to_classify():
    rec = case_record(visible_head_on_case(), StraightController(stop_radius_m=3.0))  # at rest when it is hit
    assert len(rec.contacts) == 1 and not rec.contacts[0].at_fault  # the pedestrian walks into it
    assert classify_contacts(rec) == [] and METRICS["avoidable_at_fault"](rec) == 0.0


def test_rollout_matches_the_world_robot_model():
    lim, dt = RobotLimits(), 0.1
    rng = np.random.default_rng(3)
    v_cmd, w_cmd = rng.uniform(-0.5, 2.0, (4, 25)), rng.uniform(-3, 3, (4, 25))
    start = np.array([1.0, 2.0, 0.3, 0.4, -0.2])
    paths = rollout(start, v_cmd, w_cmd, lim, dt)
    for c in range(4):
        s = RobotState(*start)
        for k in range(25):
            v, w, _ = clip_command(lim, s, v_cmd[c, k], w_cmd[c, k], dt)
            s = step_unicycle(s, v, w, dt)
            np.testing.assert_allclose(paths[c, k + 1], s.as_array(), atol=1e-9)


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_a_contact_is_never_avoidable_from_its_own_step(side):
    # The recorded step into the contact turns at 2 rad/s: the partner sits 0.05 rad off square to that step's
    # displacement, on its side (at fault, as the world takes it) but behind square to the end heading. From the contact
    # step itself no manoeuvre can undo the onset; the forensics must say so (they took the end heading, once).
    from testbed.runs.forensics import _first_clear

    lim, dt = RobotLimits(accel_max_mps2=100.0, alpha_max_radps2=100.0, v_max_mps=3.0, omega_max_radps=3.0), 0.1
    robot = rollout(np.array([5.0, 10.0, 0.0, 0.0, 0.0]), [[2.0]], [[2.0 * side]], lim, dt)[0]
    chord = side * 0.1
    bearing = chord - side * (np.pi / 2 - 0.05)  # outside the turn, just ahead of square to the displacement
    partner = robot[1, :2] + 0.58 * np.array([np.cos(bearing), np.sin(bearing)])
    assert np.dot(robot[1, :2] - robot[0, :2], partner - robot[1, :2]) > 0  # at fault by the world's rule
    assert np.dot([np.cos(robot[1, 2]), np.sin(robot[1, 2])], partner - robot[1, :2]) < 0  # not by the end heading
    assert _first_clear(robot, 1, 0, partner[None], 0.6, lim, dt) == ""
