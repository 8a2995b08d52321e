"""The MPC and the sampling MPC with the oracle on the analytic version of little_0_001's contact, the
oracle's future at a track's end, and the sampling controller on the empty / blocked plaza."""

import numpy as np
import pytest

from forecaster.registry import load_forecaster
from testbed.control import load_controller
from testbed.runs.cases import biker_track_end_case, case_episode, case_record, head_on_case, plaza_scene, polyline_track, run_case
from testbed.runs.cases import Case, _scenario
from testbed.runs.forensics import classify_contacts


def test_oracle_future_reaches_the_last_logged_position_of_an_ending_track():
    ep = case_episode(biker_track_end_case(), load_controller("straight"))
    future = ep.world.logged_future(np.array([0]), steps=12, dt_s=0.4)[0]
    # the track ends at t = 1.9 s (y = 10.3): the 5th sample (t = 2.0 s) holds it, the rest are unknown
    np.testing.assert_allclose(future[4], [3.5, 10.3], atol=1e-6)
    assert np.isfinite(future[:5]).all() and np.isnan(future[5:]).all()


@pytest.mark.parametrize("controller", ["mpc", "sampling"])
def test_oracle_controllers_avoid_the_biker_whose_track_ends(controller):
    """Before issue 13 the oracle MPC hit this biker at t = 1.8 s (at fault, 1.01 m/s; reproduced with the
    old code on this case); now neither planner touches it and both reach the goal."""
    rec = case_record(biker_track_end_case(), load_controller(controller), forecaster=load_forecaster("oracle"))
    assert not rec.contacts, rec.contacts
    assert rec.terminated


def test_sampling_reaches_the_goal_in_an_empty_scene():
    case = Case("empty", plaza_scene(), _scenario((2.0, 10.0, 0.0), (17.0, 12.0)), [], prediction="cv", duration_s=25.0)
    ctrl = load_controller("sampling")
    res = run_case(case, ctrl)
    assert res.reached_goal(0.25)
    assert res.times[-1] < 20.0  # ~15.1 m at <= 1 m/s reference speed
    assert ctrl.episode_stats().fallback_steps == 0 and ctrl.episode_stats().infeasible_steps == 0
    assert np.percentile(ctrl.stats["step_ms"], 50) < 50.0  # loose: shared CI machines


def test_sampling_stops_for_a_static_agent_in_its_path():
    stand = polyline_track(np.array([[8.0, 10.0], [8.0, 10.0]]), 0.0)
    wall = ((7.6, 0.0, 8.4, 9.4), (7.6, 10.6, 8.4, 20.0))  # the agent blocks the only gap
    case = Case("blocked", plaza_scene(blocks=wall), _scenario((2.0, 10.0, 0.0), (14.0, 10.0)), [stand], prediction="static",
                duration_s=12.0)
    res = run_case(case, load_controller("sampling"))
    assert res.surface_distance().min() > 0.0  # never touches it
    assert not res.reached_goal()
    assert abs(res.robot[-1, 3]) < 0.05 and res.robot[-1, 0] < 8.0  # stopped in front of it


def test_sampling_passes_a_head_on_pedestrian():
    res = run_case(head_on_case("cv"), load_controller("sampling"))
    assert res.reached_goal() and res.surface_distance().min() > 0.1
