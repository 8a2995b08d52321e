"""The MPC and the sampling MPC with the oracle on the analytic version of little_0_001's contact, the
oracle's future at a track's end, and the sampling controller on the empty / blocked plaza."""

import numpy as np
import pytest

from forecaster.registry import load_forecaster
from testbed.control import load_controller
from testbed.runs.cases import biker_track_end_case, case_episode, case_record, head_on_case, jumping_box_case, plaza_scene
from testbed.runs.cases import polyline_track, run_case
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


def test_only_the_dense_oracle_is_told_of_a_box_that_jumps_between_two_forecast_samples():
    """nexus_5_070's kind of contact: the 0.4 s oracle's robot meets the jump at fault, a contact the forensics call
    avoidable but not foreseen; told of the jump (``oracle-dense``, 0.1 s), the same MPC keeps clear and arrives."""
    case = jumping_box_case()
    sparse = case_record(case, load_controller("mpc"), forecaster=load_forecaster("oracle"))
    [verdict] = classify_contacts(sparse)
    assert sparse.contacts[0].at_fault and 6.1 <= sparse.contacts[0].time_s <= 6.4
    assert verdict.avoidable and np.isnan(verdict.foreseen_s)
    assert sparse.arrays["fc_traj"].shape[2] == 12 and float(sparse.arrays["fc_dt_s"]) == pytest.approx(0.4)
    dense = case_record(case, load_controller("mpc"), forecaster=load_forecaster("oracle-dense"))
    assert not dense.contacts and dense.terminated
    assert dense.arrays["fc_traj"].shape[2] == 48 and float(dense.arrays["fc_dt_s"]) == pytest.approx(0.1)


def test_sampling_reaches_the_goal_in_an_empty_scene():
    case = Case("empty", plaza_scene(), _scenario((2.0, 10.0, 0.0), (17.0, 12.0)), [], prediction="cv", duration_s=25.0)
    ctrl = load_controller("sampling")
    res = run_case(case, ctrl)
    assert res.reached_goal(0.25)
    assert res.times[-1] < 20.0  # ~15.1 m at <= 1 m/s reference speed
    assert ctrl.episode_stats().fallback_steps == 0 and ctrl.episode_stats().infeasible_steps == 0
    assert len(ctrl.stats["step_ms"]) == len(res.times)  # every step timed (speed: `testbed bench --mpc`, sampling rows)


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
    # a peaked forecast: 95 % on a mode that walks away, 5 % on the one closing in. The default checks
    # every mode (as it does all 20 of a uniform cv-noise), so the unlikely one stops the robot; a 0.1
    # floor would see only the likely mode, as it used to for p2t's small modes
    away = np.stack([np.full(13, 1.4), 1.5 * tau], axis=1)  # from where it stands, sideways out of the path
    peaked = Forecast(np.stack([away, near.trajectories[0, 0]])[None], np.array([[0.95, 0.05]]), near.radius_m, near.valid)
    assert f.probability_floor == 0.0 and f.filter((1.2, 0.0), obs_near, peaked, lim, 0.1)[1]
    assert SafetyFilter(probability_floor=0.1).filter((1.2, 0.0), obs_near, peaked, lim, 0.1)[1] == ""


def test_sampling_counts_its_failure_path_when_an_agent_stands_on_it():
    from testbed.runs.cases import overlap_case

    ctrl = load_controller("sampling")
    run_case(overlap_case(), ctrl)
    st = ctrl.episode_stats()
    assert st.steps > 0 and st.infeasible_steps > 0 and st.fallback_steps >= st.infeasible_steps and st.solver_failures == 0


def _observe(t, robot, xy, vel, ids, radius=0.5):
    from testbed.control.base import ControlObservation

    xy = np.atleast_2d(np.asarray(xy, float))
    return ControlObservation(t, np.asarray(robot, float), np.array([20.0, 0.0]), xy, np.atleast_2d(np.asarray(vel, float)),
                              np.full(len(xy), radius), np.asarray(ids))


def test_tracker_flags_first_sight_only_for_agents_that_appear_after_the_start():
    from testbed.control.safety import AgentTracker

    tr, robot = AgentTracker(unknown_for_s=0.1), [0.0, 0.0, 0.0, 1.0, 0.0]  # first sight = the first step alone
    first, _ = tr.update(_observe(0.0, robot, [[5.0, 1.0]], [[0.0, 0.0]], [7]), 0.1)
    assert not first.any()  # present at the first step: its velocity comes from the logged history
    first, _ = tr.update(_observe(0.1, robot, [[5.0, 1.0], [3.0, -2.0]], [[0.0, 0.0]] * 2, [7, 9]), 0.1)
    assert first.tolist() == [False, True]
    first, _ = tr.update(_observe(0.2, robot, [[3.0, -2.0], [5.0, 1.0]], [[0.0, 0.0]] * 2, [9, 7]), 0.1)
    assert not first.any()  # slots may be reordered: it is the id that counts


def test_tracker_keeps_a_new_agents_velocity_unknown_for_unknown_for_s():
    from testbed.control.safety import AgentTracker

    assert AgentTracker().unknown_for_s == 0.4  # the default: the forecast period
    robot = [0.0, 0.0, 0.0, 1.0, 0.0]
    for unknown_for_s, want in ((0.1, [True, False, False, False, False]), (0.4, [True, True, True, True, False])):
        tr = AgentTracker(unknown_for_s=unknown_for_s)
        tr.update(_observe(0.0, robot, [[5.0, 1.0]], [[0.0, 0.0]], [7]), 0.1)  # agent 7: there from the start
        got = []
        for k in range(1, 6):  # agent 9 appears at t = 0.1 s and walks on
            first, _ = tr.update(_observe(0.1 * k, robot, [[5.0, 1.0], [3.0 - 0.15 * k, -2.0]], [[0.0, 0.0]] * 2, [7, 9]), 0.1)
            assert not first[0]
            got.append(bool(first[1]))
        assert got == want


def test_tracker_jitter_is_the_largest_second_difference_over_its_window():
    from testbed.control.safety import AgentTracker

    tr, robot = AgentTracker(window_s=0.5), [0.0, 0.0, 0.0, 0.0, 0.0]
    walk = [[5.0 + 0.12 * k, 0.0] for k in range(4)]  # a steady 1.2 m/s walker: second differences 0
    walk[2][1] = 0.6  # ... whose box jumps 0.6 m sideways for one step and back
    jit = [tr.update(_observe(0.1 * k, robot, [p], [[0.0, 0.0]], [3]), 0.1)[1][0] for k, p in enumerate(walk)]
    assert jit[:2] == [0.0, 0.0]
    np.testing.assert_allclose(jit[2:], [0.6, 1.2], atol=1e-9)  # |p2 - 2p1 + p0| = 0.6, |p3 - 2p2 + p1| = 1.2
    for k in range(4, 10):  # steady again: the jump leaves the 0.5 s window
        last = tr.update(_observe(0.1 * k, robot, [[5.0 + 0.12 * k, 0.0]], [[0.0, 0.0]], [3]), 0.1)[1][0]
    assert last == pytest.approx(0.0, abs=1e-9)


def test_safety_filter_brakes_at_first_sight_of_an_agent_whose_velocity_is_unknown():
    """quad_0's biker, made analytic: it appears 2.9 m from a robot driving at 1 m/s (the world reports
    velocity 0 in that step, and no forecast has it yet). Treated as standing, the robot drives on; as
    possibly riding at 5 m/s in any direction, it is overridden (the forensics found braking in that very
    step was the way clear; turning away at once is, by the at-fault rule, another)."""
    from testbed.control.base import Forecast
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim, robot = RobotLimits(), [0.0, 0.0, 0.0, 1.0, 0.0]
    obs = _observe(3.0, robot, [[2.0, -2.1]], [[0.0, 0.0]], [4])
    new = np.array([True])
    f = SafetyFilter()
    command, why = f.filter((1.0, 0.0), obs, Forecast.empty(), lim, 0.1, first_sight=new)
    assert why and command != (1.0, 0.0)
    assert f.filter((1.0, 0.0), obs, Forecast.empty(), lim, 0.1, first_sight=~new)[1] == ""  # seen before, standing
    assert SafetyFilter(unknown_speed_mps=0.0).filter((1.0, 0.0), obs, Forecast.empty(), lim, 0.1, first_sight=new)[1] == ""
    far = _observe(3.0, robot, [[14.0, -2.1]], [[0.0, 0.0]], [4])  # 14 m away: it cannot arrive before the robot could stop
    assert f.filter((1.0, 0.0), far, Forecast.empty(), lim, 0.1, first_sight=new)[1] == ""
    moving = _observe(3.1, robot, [[1.0, -2.1]], [[0.0, 4.5]], [4])  # next step: its own velocity, extrapolated
    assert f.filter((1.0, 0.0), moving, Forecast.empty(), lim, 0.1, first_sight=~new)[1]


def test_an_agent_of_unknown_velocity_leaves_no_gap_to_drive_through():
    """deathCircle_4_005 (a non-test video, session 16): a biker appears 2.86 m from a robot at 0.89 m/s. Its 5 m/s
    stand-ins were 8 rays, 45° apart; holding speed straight on passed between two of them, the filter sent it, and
    the biker met the robot 0.6 s later. "Any direction" is a disc growing at 5 m/s: from every bearing on that ring
    the robot must brake, whichever way it would turn."""
    from testbed.control.base import Forecast
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim, robot, f = RobotLimits(), [0.0, 0.0, 0.0, 0.89, 0.0], SafetyFilter()
    for bearing in np.radians(np.arange(0.0, 360.0, 5.0)):
        obs = _observe(3.0, robot, [[2.86 * np.cos(bearing), 2.86 * np.sin(bearing)]], [[0.0, 0.0]], [4])
        command, why = f.filter((0.9, 0.0), obs, Forecast.empty(), lim, 0.1, first_sight=np.array([True]))
        assert why.startswith("brake") and command[0] == lim.v_min_mps, (np.degrees(bearing), why)


def test_safety_filter_keeps_braking_for_a_new_agent_until_a_forecast_can_hold_it():
    """nexus_4's pedestrian, made analytic: it appears 1.5 m beside a robot driving at 1 m/s, and in the next step its
    box has moved 0.15 m away (one 0.1 s difference of a wobbling box: "walking away at 1.5 m/s"). With the velocity
    known after one step, the filter lets the robot drive on in that step (the non-test videos' oracle was then hit,
    braking, at 0.1-0.3 m/s); kept unknown for the forecast period (``unknown_for_s`` 0.4 s), it keeps braking."""
    from testbed.control.base import Forecast
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim, robot = RobotLimits(), [0.0, 0.0, 0.0, 1.0, 0.0]
    seen = [_observe(3.0, robot, [[1.0, 1.2]], [[0.0, 0.0]], [5]), _observe(3.1, robot, [[1.15, 1.2]], [[1.5, 0.0]], [5])]
    decisions = {}
    for unknown_for_s in (0.1, 0.4):
        f = SafetyFilter(unknown_for_s=unknown_for_s)
        tracker = f.tracker()
        tracker.update(_observe(2.9, robot, np.zeros((0, 2)), np.zeros((0, 2)), []), 0.1)  # the episode has started
        decisions[unknown_for_s] = []
        for obs in seen:
            first, jitter = tracker.update(obs, 0.1)
            decisions[unknown_for_s].append(f.filter((1.0, 0.0), obs, Forecast.empty(), lim, 0.1, first, jitter)[1])
    assert decisions[0.1][0] and decisions[0.4][0]  # first sight: both brake
    assert decisions[0.1][1] == ""  # one step later: "walking away", the command goes through
    assert decisions[0.4][1]  # still unknown: overridden


def test_safety_filter_keeps_its_jitter_further_from_a_jittering_agent():
    """nexus_5's car boxes jump ~0.7 m towards the robot and back between two 0.4 s forecast samples; a
    perfect forecast passes 0.4 m clear of the disc, the filter with the car's observed jitter (beyond the
    usual wobble) does not."""
    from testbed.control.base import Forecast
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim, robot = RobotLimits(), [0.0, 0.0, 0.0, 1.0, 0.0]
    car = np.tile([[1.2, 2.0]], (13, 1))  # a parked car 2 m beside the robot's line, just ahead (surface gap 0.5 m)
    fc = Forecast(car[None, None], np.ones((1, 1)), np.array([1.2]), np.ones(1, bool))
    obs = _observe(7.0, robot, car[:1], [[0.0, 0.0]], [35], radius=1.2)
    f = SafetyFilter()
    assert f.filter((1.0, 0.0), obs, fc, lim, 0.1)[1] == ""
    assert f.filter((1.0, 0.0), obs, fc, lim, 0.1, jitter_m=np.array([1.0]))[1]  # 0.7 m above the 0.3 m deadband
    assert f.filter((1.0, 0.0), obs, fc, lim, 0.1, jitter_m=np.array([0.3]))[1] == ""  # a box's usual wobble
    assert SafetyFilter(max_jitter_margin_m=0.2).filter((1.0, 0.0), obs, fc, lim, 0.1, jitter_m=np.array([1.0]))[1] == ""
    # a deadband at the usual box wobble: 0.7 m of jitter still counts 0.4 m, a walker's 0.2 m nothing
    np.testing.assert_allclose(SafetyFilter(jitter_deadband_m=0.3).jitter_margin(np.array([0.7, 0.2, np.nan])), [0.4, 0.0, 0.0])


def test_at_fault_onsets_counts_towards_from_the_margin_past_square():
    """The world's rule is a positive velocity component towards the partner (90°); the filter's margin counts
    up to 90° + margin, so a partner 5° past square is "towards" with a 10° margin and 15° past is not."""
    from testbed.control.rollout import at_fault_onsets

    start, path = np.zeros(5), np.array([[[0.1, 0.0, 0.0, 1.0, 0.0]]])  # one step along +x at 1 m/s
    for past_square_deg, towards_with_margin in ((5.0, True), (15.0, False)):
        a = np.deg2rad(90.0 + past_square_deg)
        partner = (path[0, 0, :2] + 0.5 * np.array([np.cos(a), np.sin(a)]))[None, None]  # [P, T+1, 2], inside reach
        reach = np.array([0.6])
        assert not at_fault_onsets(path, partner, reach, 0.1, start=start)[0]
        assert at_fault_onsets(path, partner, reach, 0.1, start=start,
                               towards_margin_rad=np.deg2rad(10.0))[0] == towards_with_margin


def test_the_filters_angle_margin_keeps_a_robot_off_the_knife_edge_of_an_inexact_forecast():
    """quad_2_001 / 105 (p2t, session 17): the filter let the robot slide past a pedestrian that its forecast put
    just past square (≈ 97°); the real one was a few degrees nearer and touched the robot while it moved towards
    it. Here the forecast holds a pedestrian standing 0.6 m away at 95° to the robot's motion (inside the filter's
    reach); the real one is at 85°, 0.62 m away, and steps towards the robot's line at 0.4 m/s. Under the world's
    90° rule the filter lets the robot slide on, into an at-fault contact with the real one; with its 10° margin
    it sends a manoeuvre that turns away, clear of both."""
    from testbed.control.base import Forecast
    from testbed.control.rollout import at_fault_onsets, rollout
    from testbed.control.safety import SafetyFilter
    from testbed.scenario.spec import RobotLimits

    lim, robot, tau = RobotLimits(), np.array([0.0, 0.0, 0.0, 0.3, 0.0]), 0.1 * np.arange(21)

    def at(bearing_deg: float, distance_m: float) -> np.ndarray:
        return distance_m * np.array([np.cos(np.deg2rad(bearing_deg)), np.sin(np.deg2rad(bearing_deg))])

    told = np.tile(at(95.0, 0.6), (13, 1))
    real = at(85.0, 0.62)[None] + tau[:, None] * np.array([0.0, -0.4])
    fc = Forecast(told[None, None], np.ones((1, 1)), np.array([0.3]), np.ones(1, bool))
    obs = _observe(3.0, robot, told[:1], [[0.0, 0.0]], [4], radius=0.3)

    def at_fault_with_the_real_one(command: tuple[float, float]) -> bool:  # the world's rule, 2 s of the command
        path = rollout(robot, [[command[0]] * 20], [[command[1]] * 20], lim, 0.1)[:, 1:]
        return bool(at_fault_onsets(path, real[None, 1:], np.array([0.3 + 0.3]), 0.1, start=robot)[0])

    slide = (0.3, 0.0)
    assert SafetyFilter(towards_margin_deg=0.0).filter(slide, obs, fc, lim, 0.1) == (slide, "")
    assert at_fault_with_the_real_one(slide)
    assert SafetyFilter().towards_margin_deg == 10.0
    sent, why = SafetyFilter().filter(slide, obs, fc, lim, 0.1)
    assert why and "none clear" not in why and sent[1] < 0  # turning away from it (it is on the left)
    assert not at_fault_with_the_real_one(sent)
