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


def test_safety_filter_replaces_a_command_into_a_forecast_agent_and_keeps_a_clear_one():
    from testbed.control.base import ControlObservation, Forecast
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim = RobotLimits()
    tau = 0.4 * np.arange(13)
    walker = np.stack([3.0 - 1.5 * tau, np.full(13, 0.0)], axis=1)  # 3 m ahead, coming at 1.5 m/s
    fc = Forecast(walker[None, None], np.ones((1, 1)), np.array([0.3]), np.ones(1, bool))
    obs = ControlObservation(0.0, np.array([0.0, 0.0, 0.0, 1.2, 0.0]), np.array([10.0, 0.0]), walker[:1], np.array([[-1.5, 0.0]]),
                             np.array([0.3]), np.array([0]))
    f = SafetyFilter()
    (v, w), why = f.filter((1.2, 0.0), obs, fc, lim, 0.1)  # braking from 1.2 m/s takes 0.8 s and 0.48 m: still clear
    assert why == "" and (v, w) == (1.2, 0.0)
    near = Forecast((walker - [1.6, 0.0])[None, None], np.ones((1, 1)), np.array([0.3]), np.ones(1, bool))
    obs_near = ControlObservation(0.0, obs.robot, obs.goal, near.trajectories[:, 0, 0], obs.agent_velocities, obs.agent_radius_m, obs.agent_ids)
    (v, w), why = f.filter((1.2, 0.0), obs_near, near, lim, 0.1)  # 1.4 m ahead at 2.7 m/s closing: no brake-only escape
    assert why and (v, w) != (1.2, 0.0)
    rare = Forecast(near.trajectories, np.full((1, 1), 0.05), near.radius_m, near.valid)  # only the top mode is always kept
    assert f.filter((1.2, 0.0), obs_near, rare, lim, 0.1)[1]


def test_sampling_counts_its_failure_path_when_an_agent_stands_on_it():
    from testbed.runs.cases import overlap_case

    ctrl = load_controller("sampling")
    run_case(overlap_case(), ctrl)
    st = ctrl.episode_stats()
    assert st.steps > 0 and st.infeasible_steps > 0 and st.fallback_steps >= st.infeasible_steps and st.solver_failures == 0
