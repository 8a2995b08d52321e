"""MPC on analytic cases (no SDD): a tiny closed loop with scripted agents and hand-made forecasts."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.control import load_controller
from testbed.runs import cases
from testbed.control.base import ControlObservation, Forecast
from testbed.control.mpc import MPCController, MPCOptions
from testbed.control.mpc_problem import get_problem

MARGIN = MPCOptions().safety_margin_m
TOL_M = 0.01  # numerical tolerance of the solver on an active clearance constraint


@pytest.fixture(scope="module")
def mpc() -> MPCController:
    return MPCController()


@pytest.fixture(scope="module")
def head_on(mpc):
    cv = cases.run_case(cases.head_on_case("cv"), mpc)
    static = cases.run_case(cases.head_on_case("static"), mpc)
    return cv, static


def test_head_on_cv_prediction_passes_with_margin(head_on):
    cv, _ = head_on
    assert cv.surface_distance().min() >= MARGIN - TOL_M
    assert cv.reached_goal()
    assert cv.stats["fallbacks"] == 0


def test_head_on_static_prediction_comes_closer(head_on):
    cv, static = head_on
    assert static.surface_distance().min() < cv.surface_distance().min() - 0.1
    assert static.surface_distance().min() < MARGIN  # with a "stays put" forecast the robot is surprised


@pytest.mark.parametrize("p_left", [0.5, 0.05, 0.95])
def test_bimodal_keeps_clear_of_likely_branches(mpc, p_left):
    res = cases.run_case(cases.bimodal_case(p_left, follow=0 if p_left >= 0.5 else 1), mpc)
    probs = res.case.probs[0]
    for mode, p in enumerate(probs):
        if p >= 0.5:
            assert res.branch_distance(0, mode) >= MARGIN - TOL_M, (mode, p)
    assert res.reached_goal()


def test_bimodal_rare_branch_is_weighted_less(mpc):
    even = cases.run_case(cases.bimodal_case(0.5, follow=0), mpc)
    skewed = cases.run_case(cases.bimodal_case(0.05, follow=1), mpc)  # left (head-on side) is the rare one
    assert even.branch_distance(0, 0) >= MARGIN - TOL_M and even.branch_distance(0, 1) >= MARGIN - TOL_M
    assert skewed.branch_distance(0, 0) < even.branch_distance(0, 0)


def test_goal_behind_obstacle_goes_around(mpc):
    res = cases.run_case(cases.obstacle_case(), mpc)
    assert res.reached_goal()
    assert res.obstacle_clearance() >= MPCOptions().static_margin_m - TOL_M
    assert mpc.path is not None and mpc.path.found
    assert mpc.path.length_m > 15.0  # longer than the straight 14 m: around the block


@pytest.mark.parametrize("theta", [np.pi, -np.pi / 2])
def test_turns_on_the_spot_when_facing_away(mpc, theta):
    case = cases.obstacle_case()
    case.scenario = case.scenario.with_(robot_start=(3.0, 10.0, theta))
    res = cases.run_case(case, mpc)
    assert res.reached_goal() and res.stats["fallbacks"] == 0


def test_infeasible_start_falls_back_without_exception(mpc):
    res = cases.run_case(cases.overlap_case(), mpc)
    st = res.stats
    assert st["fallbacks"] > 0 and st["infeasible"] > 0
    assert np.isfinite(res.commands).all()
    assert (res.commands[:10, 0] <= 1e-6).all()  # braking from rest while every plan cuts deeper into the disc
    # then it leaves: a plan that does not cut deeper than the robot already is is followed, away from the agent
    gap = res.surface_distance().ravel()
    assert res.commands[:, 0].max() > 0.5 and (np.diff(gap) >= -1e-6).all() and gap[-1] > gap[0]


# The disc rows stop the robot 0.22 m from the pair. The halfplane rows let it come to 0.07 m: the tangent
# half-planes facing a plan that runs between two agents 0.9 m apart are parallel walls either side of it,
# which do not block the approach (their slack is shared), so the safety filter stops it (one override).
@pytest.mark.parametrize("form, clearance_m", [("disc", 0.1), ("halfplane", 0.05)])
def test_a_wedged_robot_plans_around_the_standing_agents(form, clearance_m):
    never = cases.run_case(cases.wedged_case(), MPCController(MPCOptions(stuck_s=float("inf"), agent_constraint=form)))
    assert not never.reached_goal() and never.stats["detours"] == 0  # stands in front of the gap all episode
    ctrl = MPCController(MPCOptions(agent_constraint=form))
    res = cases.run_case(cases.wedged_case(), ctrl)
    assert res.reached_goal() and ctrl.stats["detours"] >= 1 and res.surface_distance().min() > clearance_m


def test_solver_failure_counts_and_brakes():
    ctrl = MPCController(MPCOptions(max_iter=1))  # neither solver can converge in one iteration
    case = cases.head_on_case("cv")
    case.duration_s = 2.0
    res = cases.run_case(case, ctrl)
    st = res.stats
    assert st["failures"] == st["steps"] and st["fallbacks"] == st["steps"] and st["rescues"] == 0
    assert st["used"]["brake"] == st["steps"]
    assert np.isfinite(res.commands).all() and (res.commands[:, 0] == 0).all()


def test_brake_fallback_decelerates_along_previous_plan(mpc, monkeypatch):
    """Solve normally for 3 s, then make every solve fail: v drops at the acceleration limit, ω follows the old plan."""
    from testbed.control.mpc_problem import SolveResult

    case = cases.obstacle_case()  # the path turns, so the previous plan has ω != 0
    sc = case.scenario
    mpc.reset(sc, case.scene)
    state = cases.RobotState(*sc.robot_start)
    goal = np.asarray(sc.goal)
    empty = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    for n in range(30):
        v, w = mpc.act(cases.ControlObservation(n * sc.dt_s, state.as_array(), goal, *empty), Forecast.empty())
        state = cases.step_unicycle(state, *cases.clip_command(sc.robot, state, v, w, sc.dt_s)[:2], sc.dt_s)
    plan = mpc.last_plan.copy()
    monkeypatch.setattr(type(mpc.problem), "solve", lambda self, name, w0, *a: SolveResult(False, np.full_like(w0, np.nan), 1, "forced", 0.0, name))
    before = mpc.stats["fallbacks"]
    t0 = 30 * sc.dt_s
    v, w = mpc.act(cases.ControlObservation(t0, state.as_array(), goal, *empty), Forecast.empty())
    assert mpc.stats["fallbacks"] == before + 1
    assert v == pytest.approx(max(0.0, state.v_mps - sc.robot.accel_max_mps2 * sc.dt_s))
    t_nodes = mpc.options.step_s * np.arange(mpc.options.horizon_steps + 1)
    assert w == pytest.approx(np.interp(sc.dt_s + sc.dt_s, t_nodes, plan[:, 4]))  # plan issued one step earlier


def test_fallback_solver_rescues_primary_failure(mpc, monkeypatch):
    real = type(mpc.problem).solve
    calls = []

    def flaky(self, name, *args):
        calls.append(name)
        res = real(self, name, *args)
        return res if name == "ipopt" else res.__class__(False, res.w, res.iterations, "forced", res.seconds, name)

    monkeypatch.setattr(type(mpc.problem), "solve", flaky)
    case = cases.head_on_case("cv")
    case.duration_s = 1.0
    st = cases.run_case(case, mpc).stats
    assert st["failures"] == st["rescues"] == st["used"]["ipopt"] == st["steps"] and st["fallbacks"] == 0, st
    assert calls[:2] == ["fatrop", "ipopt"]


def test_nan_and_missing_forecasts_do_not_break_it(mpc):
    case = cases.head_on_case("cv")
    sc = case.scenario
    mpc.reset(sc, case.scene)
    traj = np.zeros((3, 2, 13, 2)) + [[[[6.0, 10.0]]], [[[8.0, 11.0]]], [[[np.nan, np.nan]]]]
    traj[0, 1] = np.nan  # one mode of agent 0 is NaN
    fc = Forecast(traj, np.array([[0.5, 0.5], [1.0, 0.0], [0.5, 0.5]]), np.full(3, 0.3), np.array([True, True, False]))
    pos = np.array([[6.0, 10.0], [8.0, 11.0], [np.nan, np.nan]])
    obs = ControlObservation(0.0, np.array([3.0, 10.0, 0.0, 0.5, 0.0]), np.array(sc.goal), pos, np.zeros((3, 2)), np.full(3, 0.3))
    v, w = mpc.act(obs, fc)
    assert np.isfinite([v, w]).all()
    assert mpc.last_slots.n_used == 2


def test_pickles_without_solver(mpc):
    import pickle

    clone = pickle.loads(pickle.dumps(mpc))
    assert clone.options == mpc.options and clone.problem is mpc.problem


def test_time_budget_counts_late_solves_as_fallbacks():
    ctrl = MPCController(MPCOptions(time_budget_s=1e-7))
    res = cases.run_case(cases.overlap_case(), ctrl)
    assert res.stats["over_budget"] + res.stats["infeasible"] == res.stats["fallbacks"] == res.stats["steps"]


def test_deterministic(mpc):
    a = cases.run_case(cases.head_on_case("cv"), mpc)
    b = cases.run_case(cases.head_on_case("cv"), MPCController())
    np.testing.assert_array_equal(a.commands, b.commands)


def test_nlp_built_once_and_shared(mpc):
    before = get_problem.cache_info()
    other = MPCController()
    cases.run_case(cases.overlap_case(), other)
    after = get_problem.cache_info()
    assert other.problem is mpc.problem
    assert after.misses == before.misses


def test_stats_report(mpc):
    st = mpc.stats
    for key in ("solver", "solve_times_ms", "failures", "fallbacks", "fallback_rate", "solve_ms_p95", "iterations"):
        assert key in st
    assert st["solver"] == "fatrop" and st["fallback_solver"] == "ipopt"
    assert len(st["solve_times_ms"]) == st["steps"]
    assert sum(st["used"].values()) == st["steps"]


def test_solver_is_silent(capfd):
    ctrl = MPCController(MPCOptions(solver="ipopt", fallback_solver="fatrop", max_agents=2, max_modes=1))
    cases.run_case(cases.overlap_case(), ctrl)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        MPCController().act(
            ControlObservation(0.0, np.zeros(5), np.ones(2), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)), Forecast.empty()
        )


def test_load_controller_builds_options_from_scenario_options():
    sc = cases.head_on_case().scenario.with_(controller_options=(("safety_margin_m", 0.3), ("max_agents", 4)))
    ctrl = load_controller("mpc", **sc.options)
    assert isinstance(ctrl, MPCController)
    assert ctrl.options.safety_margin_m == 0.3 and ctrl.options.agent_slots == 4 * 3


@pytest.mark.parametrize(
    "field, value",
    [("horizon_steps", 2), ("step_s", 0.0), ("safety_margin_m", -0.1), ("max_modes", 0), ("w_slack", 0.0),
     ("solver", "qrqp"), ("fallback_solver", "osqp"), ("horizon_steps", 20.0), ("min_mode_probability", float("nan")),
     ("mode_selection", "spread"), ("agent_constraint", "cone"), ("iteration_budget", -1), ("iteration_budget", 2.0)],
)  # fmt: skip
def test_options_validated(field, value):
    with pytest.raises(ValueError, match=field):
        MPCOptions(**{field: value})


def test_unknown_option_lists_valid_ones():
    with pytest.raises(ValueError, match="valid options.*horizon_steps"):
        load_controller("mpc", horizon=10)


def test_nearest_per_stage_takes_the_slots_near_each_step():
    # the plan runs along x; slot 0 is beside it at steps 1-2 and far later, slot 1 the other way round,
    # slot 2 is parked: with one row per stage, row 0 holds slot 0 early and slot 1 late
    from testbed.control.slots import AgentSlots, nearest_per_stage

    plan = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    far = [50.0, 50.0]
    pos = np.array([[[1.0, 0.5], [2.0, 0.5], far, far], [far, far, [3.0, 0.6], [4.0, 0.6]], [[1e3, 1e3]] * 4])
    slots = AgentSlots(pos, np.array([0.7, 0.8, 0.0]), np.array([1.0, 0.4, 0.0]), np.array([0, 1, -1]), np.array([0, 0, -1]))
    p, d, w = nearest_per_stage(slots, plan, 1)
    np.testing.assert_array_equal(p[0], [[1.0, 0.5], [2.0, 0.5], [3.0, 0.6], [4.0, 0.6]])
    np.testing.assert_array_equal(d[0], [0.7, 0.7, 0.8, 0.8])
    np.testing.assert_array_equal(w[0], [1.0, 1.0, 0.4, 0.4])
    p2, d2, _ = nearest_per_stage(slots, plan, 2)  # the parked slot only ever comes after both agents
    assert set(d2[:, 0]) == {0.7, 0.8} and p2.shape == (2, 4, 2)
    with pytest.raises(ValueError, match="n_rows"):
        nearest_per_stage(slots, plan, 4)


def test_stage_rows_keep_a_crowd_clear_with_a_tenth_of_the_rows():
    # 20 walkers × 3 fanned CV modes (the middle one is the truth) = 60 slots through 6 rows per stage:
    # the NLP is the 6-row one and the robot keeps the margin to every walker, as with a row per slot
    from testbed.bench.mpc import _FanCase

    base = {"max_agents": 20, "max_modes": 3, "min_mode_probability": 0.0, "consider_radius_m": 1e3, "safety_filter": False}
    out = {}
    for rows in (0, 6):
        case = _FanCase(20, 3, 0)
        case.duration_s = 8.0
        ctrl = MPCController(MPCOptions.from_dict({**base, "stage_rows": rows}))
        out[rows] = cases.run_case(case, ctrl)
        assert ctrl.problem.shape.agent_slots == (rows or 60)
        assert out[rows].stats["fallbacks"] == 0
    for res in out.values():
        assert np.nanmin(res.surface_distance()) >= MARGIN - TOL_M
    np.testing.assert_allclose(out[6].robot[-1, :2], out[0].robot[-1, :2], atol=0.5)


def test_bench_times_the_stage_rows_beside_a_row_per_slot():
    from testbed.bench.mpc import bench_mpc, format_bench

    out = bench_mpc(agents=(2,), modes=(3,), solvers=("fatrop", "sampling"), solves=3, stage_rows=(0, 2, 6))
    got = [(r["solver"], r["constraint"], r["stage_rows"]) for r in out["configs"]]
    # 6 rows >= 6 slots is skipped; the sampling planner has no rows and no constraint form
    assert got == [("fatrop", "disc", 0), ("fatrop", "disc", 2), ("fatrop", "halfplane", 0), ("fatrop", "halfplane", 2),
                   ("sampling", "-", 0)]
    assert all(r["solves"] == 3 and r["p95_ms"] > 0 for r in out["configs"])
    table = [line.split() for line in format_bench(out).splitlines()]
    assert table[0][4:6] == ["rows", "form"] and [row[4:6] for row in table[1:]] == [
        ["-", "disc"], ["2", "disc"], ["-", "halfplane"], ["2", "halfplane"], ["-", "-"]]


def test_bench_times_a_smaller_mpc_in_the_same_crowd():
    from testbed.bench.mpc import bench_mpc, format_bench

    # a 2-agent MPC gets a row of its own in the 3-walker crowd (not in the 2-walker one)
    out = bench_mpc(agents=(2, 3), modes=(1,), solvers=("fatrop",), solves=3, stage_rows=(0,), constraints=("disc",),
                    small_mpc_agents=2)
    got = [(r["agents"], r["crowd"], r["slots"]) for r in out["configs"]]
    assert got == [(2, 2, 2), (3, 3, 3), (2, 3, 2)]
    table = [line.split() for line in format_bench(out).splitlines()]
    assert table[0][:2] == ["agents", "crowd"] and [row[:2] for row in table[1:]] == [["2", "2"], ["3", "3"], ["2", "3"]]
    no_extra = bench_mpc(agents=(3,), modes=(1,), solvers=("fatrop",), solves=3, stage_rows=(0,), constraints=("disc",),
                         small_mpc_agents=0)
    assert [r["agents"] for r in no_extra["configs"]] == [3]


def test_swept_halfplanes_clear_the_agent_between_samples():
    from testbed.control.halfplanes import swept_halfplanes

    robot = np.array([-5.0, 0.0])
    standing = np.zeros((1, 3, 2))
    plan = np.array([[3.0, 4.0], [3.0, 4.0], [3.0, 4.0]])
    support, n = swept_halfplanes(standing, np.array([0.8]), plan, robot)
    np.testing.assert_allclose(n[0], [[0.6, 0.8]] * 3)  # from the agent towards the plan
    np.testing.assert_allclose(support[0], 0.0, atol=1e-12)

    moving = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]])  # 1 m per step along +x
    plan = np.array([[0.0, 2.0], [3.0, 1.0], [2.0, 1.0]])
    support, n = swept_halfplanes(moving, np.array([0.8]), plan, robot)
    # step 2 sweeps x in [0.5, 1.5]; the plan point (3, 1) is nearest its end (1.5, 0)
    np.testing.assert_allclose(n[0, 1], np.array([1.5, 1.0]) / np.hypot(1.5, 1.0))
    np.testing.assert_allclose(support[0, 1], [1.5, 0.0])
    for k, (lo, hi) in enumerate([(-0.5, 0.5), (0.5, 1.5), (1.5, 2.5)]):  # the whole swept segment is behind the plane
        swept = np.stack([np.linspace(lo, hi, 11), np.zeros(11)], axis=1)
        assert (swept @ n[0, k] <= support[0, k] @ n[0, k] + 1e-12).all()

    inside = np.array([[[-4.6, 0.0], [-4.0, 0.0], [-3.4, 0.0]]])  # its disc holds the robot at step 1
    support, n = swept_halfplanes(inside, np.array([0.8]), np.array([[-3.0, 0.0]] * 3), robot)
    np.testing.assert_allclose(n[0], [[-1.0, 0.0]] * 3)  # every step: towards the robot, not the plan beyond


def test_halfplane_rows_keep_a_crowd_clear():
    # the half-plane n · (p − a) ≥ d lies inside ‖p − a‖ ≥ d, so a plan that keeps it keeps the disc
    # clearance; 20 walkers × 3 fanned modes through 12 half-plane rows per stage, no fallback
    from testbed.bench.mpc import _FanCase

    opts = {"max_agents": 20, "max_modes": 3, "min_mode_probability": 0.0, "consider_radius_m": 1e3, "safety_filter": False,
            "stage_rows": 12, "agent_constraint": "halfplane"}
    case = _FanCase(20, 3, 0)
    case.duration_s = 8.0
    ctrl = MPCController(MPCOptions.from_dict(opts))
    res = cases.run_case(case, ctrl)
    assert ctrl.problem.shape.agent_constraint == "halfplane" and ctrl.problem.shape.agent_slots == 12
    assert res.stats["fallbacks"] == 0
    assert np.nanmin(res.surface_distance()) >= MARGIN - TOL_M
    # it does not buy the clearance by standing: 3.90 m towards the goal in the 8 s (disc rows: 3.98 m)
    assert res.robot[-1, 0] - res.robot[0, 0] > 3.5


def test_swept_halfplanes_keep_the_oracle_off_a_fast_bikers_line():
    # little_0_001's 6 m/s biker (biker_track_end_case): it moves 1.8 m per MPC step. Half-planes facing the
    # plan at the samples alone let the oracle robot stop 0.6 m from its line, where the biker touched it
    # between two samples (surface distance -0.03 m); the swept segments keep it 0.28 m clear
    from forecaster.registry import load_forecaster

    rec = cases.case_record(cases.biker_track_end_case(), MPCController(MPCOptions(agent_constraint="halfplane")),
                            forecaster=load_forecaster("oracle"))
    assert not rec.contacts and rec.terminated
    assert np.nanmin(rec.min_dist_agents_m) > 0.2


def test_jit_compiled_solver_drives_the_same_robot_and_is_loaded_from_its_cache(tmp_path, monkeypatch):
    """``jit=True`` compiles the NLP's functions to C: the head-on case must come out the same to the last bit, and a
    second build of the shape (a new process, here a new MPCProblem) must load the cached file, not compile again."""
    from testbed.control.mpc_problem import MPCProblem

    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path))
    small = {"max_agents": 1, "max_modes": 1, "static_slots": 2, "fallback_solver": "none"}
    compiled = MPCController(**small, jit=True)
    plain = MPCController(**small)
    got = cases.run_case(cases.head_on_case("cv"), compiled)
    want = cases.run_case(cases.head_on_case("cv"), plain)
    assert compiled.problem.jit_file is not None and compiled.problem.jit_file.parent == tmp_path / "mpc"
    np.testing.assert_array_equal(got.robot, want.robot)
    assert got.reached_goal() and got.stats["fallbacks"] == 0
    files = {f: f.stat().st_mtime_ns for f in (tmp_path / "mpc").iterdir()}
    again = MPCProblem(compiled.shape)
    assert again.jit_file == compiled.problem.jit_file
    assert {f: f.stat().st_mtime_ns for f in (tmp_path / "mpc").iterdir()} == files  # loaded, nothing (re)written


def test_bench_jit_times_both_builds_on_the_same_nlps(tmp_path, monkeypatch):
    from testbed.bench.mpc import bench_jit

    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path))
    out = bench_jit(n_agents=1, n_modes=1, stage_rows=0, seeds=1, solves=3, repeats=1)
    assert out["solves"] == 3 and out["identical"] is True
    assert out["jit_file"].startswith(str(tmp_path)) and out["plain_p95_ms"] > 0 and out["jit_p95_ms"] > 0
    assert out["ratio_median"] > 0


def test_buffered_solve_gives_the_keyword_calls_solution_and_stats():
    """``MPCProblem.solve`` calls the solver through CasADi's function buffer (no numpy → DM conversions): on the bench
    crowd's recorded NLPs it must return what the plain keyword call returns, to the last bit, with its iterations."""
    from testbed.bench.mpc import recorded_nlps

    shape, record = recorded_nlps(3, 1, {"stage_rows": 0}, seeds=1, solves=5)
    problem = get_problem(shape)
    fn = problem.solvers["fatrop"]
    for w0, p, lbx, ubx in record:
        got = problem.solve("fatrop", w0, p, lbx, ubx)
        got_iterations = problem.stats("fatrop")["iter_count"]
        want = fn(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=problem.lbg, ubg=problem.ubg)
        assert got.ok and got.iterations == got_iterations == fn.stats()["iter_count"]
        np.testing.assert_array_equal(got.w, np.asarray(want["x"]).ravel())
        assert got.f == float(want["f"])  # the objective the brake start compares


def test_brake_start_lets_a_crossing_pedestrian_pass_instead_of_racing_it():
    """Session 13's SDD escorts, made analytic (``cases.escort_case``): a pedestrian crosses just ahead at the robot's
    pace under a fan of equally likely modes. Warm-started from its shifted plan alone, the MPC races it and is carried
    ~3 m off its route; solving from a braking guess as well, where the shifted plan's solve ends above it, lets it
    pass, keeps further from it and arrives sooner. Both solved to convergence, as when brake_start was chosen; a
    real-time MPC (session 20's iteration budget of 15) lets the pedestrian pass in the same way."""
    default = cases.run_case(cases.escort_case(), MPCController(brake_start=False, iteration_budget=0))
    braking_too = cases.run_case(cases.escort_case(), MPCController(brake_start=True, iteration_budget=0))
    budgeted = cases.run_case(cases.escort_case(), MPCController(iteration_budget=15))
    assert budgeted.robot[:, 0].max() < 5.5 and abs(budgeted.times[-1] - braking_too.times[-1]) <= 0.3
    assert np.nanmin(budgeted.surface_distance()) > np.nanmin(default.surface_distance()) + 0.3
    assert default.reached_goal() and braking_too.reached_goal()
    assert default.robot[:, 0].max() > 7.0  # escorted: > 2 m to the pedestrian's side of x = 5
    assert braking_too.robot[:, 0].max() < 5.5
    assert braking_too.times[-1] < default.times[-1] - 1.5
    assert np.nanmin(braking_too.surface_distance()) > np.nanmin(default.surface_distance()) + 0.3
    assert braking_too.stats["brake_starts"] > 0 and default.stats["brake_solves"] == default.stats["brake_starts"] == 0
    assert braking_too.stats["brake_solves"] < len(braking_too.times) / 2  # a second solve only where the first did badly


def test_brake_start_solves_once_and_drives_the_same_robot_where_no_agent_is_near():
    """The second solve is gated by the braking guess's merit: around a building with no agent, a moving plan's
    objective is always far below a standing robot's, so ``brake_start`` never solves twice and the robot's path is
    the one of the shifted warm start alone, state for state."""
    alone = cases.run_case(cases.obstacle_case(), MPCController(brake_start=False))
    gated = cases.run_case(cases.obstacle_case(), MPCController(brake_start=True))
    assert gated.reached_goal() and gated.stats["brake_solves"] == 0 == gated.stats["brake_starts"]
    np.testing.assert_array_equal(gated.robot, alone.robot)


def test_brake_guess_brakes_at_the_limit_and_stands():
    """The second warm start: speed falls by the acceleration limit per MPC step to 0 and stays there, ω eases to 0,
    its controls are the states' differences, and the heading stays continuous with the robot's."""
    mpc = MPCController()
    mpc.reset(cases.head_on_case().scenario, cases.plaza_scene())
    robot = np.array([1.0, 2.0, 3.1, 1.1, 0.8])
    w = mpc._brake_guess(robot)
    prob, o, lim = mpc.problem, mpc.options, mpc.limits
    states, acc = w[prob.x_idx], w[prob.acc_idx]
    np.testing.assert_allclose(states[0], robot)
    dv = lim.accel_max_mps2 * o.step_s
    np.testing.assert_allclose(states[:, 3], np.maximum(robot[3] - dv * np.arange(o.horizon_steps + 1), 0.0), atol=1e-12)
    assert states[-1, 4] == 0.0 and np.all(np.abs(np.diff(states[:, 2])) < 0.5)
    np.testing.assert_allclose(acc * o.step_s, np.diff(states[:, 3:5], axis=0))
    assert np.all(acc[:, 0] >= -lim.accel_max_mps2 - 1e-12)


def test_least_slacks_just_meet_every_row_and_merit_is_the_objective_there():
    """On the bench crowd's recorded NLPs: with :meth:`least_slacks` every inequality row holds and each positive slack
    has a row it just meets; at a converged solution (its slacks already least) the merit is the solver's objective."""
    from testbed.bench.mpc import recorded_nlps

    shape, record = recorded_nlps(5, 3, {"stage_rows": 0}, seeds=1, solves=6)
    problem = get_problem(shape)
    ineq = problem.ubg > 0
    for w0, p, lbx, ubx in record:
        w = problem.least_slacks(w0 + 0.3, p)  # shifted 0.3 m (and rad, m/s): some rows cut, some slacks needed
        g = np.asarray(problem.solvers["fatrop"].get_function("nlp_g")(w, p)).ravel()
        assert g[ineq].min() > -1e-9
        slack_rows = problem.ubg > 0
        for j in problem.slack_idx.ravel():
            if w[j] > 0:  # some row of this slack is met with equality; lowering the slack would break it
                lower = w.copy()
                lower[j] *= 0.999
                g_lower = np.asarray(problem.solvers["fatrop"].get_function("nlp_g")(lower, p)).ravel()
                assert g_lower[slack_rows].min() < -1e-12 and np.abs(g[slack_rows]).min() < 1e-9
        sol = problem.solve("fatrop", w0, p, lbx, ubx)
        # equal to the solver's tolerance: its slacks sit ~1e-6 from least, times the penalty weight 1000
        assert sol.ok and problem.merit(sol.w, p) == pytest.approx(sol.f, abs=2e-3)


@pytest.mark.parametrize("options", [{"agent_constraint": "halfplane"}, {"static_slots": 0}, {"stage_rows": 0, "max_agents": 2}])
def test_brake_start_runs_with_every_row_layout(options):
    """The least-slack merit is built from whatever rows the shape has (half-planes, no obstacle rows, a row per
    slot): the brake start must run and reach the goal in each."""
    result = cases.run_case(cases.escort_case(), MPCController(brake_start=True, **options))
    assert result.reached_goal() and result.stats["failures"] == 0


def test_an_iteration_budget_drives_on_from_capped_iterates_where_max_iter_would_fail():
    # 3 iterations are far too few to converge from any warm start, so nearly every solve stops at the limit. As
    # ``max_iter`` that is a failure (the IPOPT fallback rescues it); as
    # ``iteration_budget`` the capped iterate is the plan, the next step goes on from it, and the robot still passes
    # the head-on walker and arrives.
    budget = cases.run_case(cases.head_on_case("cv"),
                            MPCController(MPCOptions(iteration_budget=3, finish_capped_cuts=False,
                                                     finish_capped_overrides=False, jit=False)))
    capped_as_failure = cases.run_case(cases.head_on_case("cv"), MPCController(MPCOptions(max_iter=3, jit=False)))
    steps = budget.stats["steps"]
    assert budget.stats["capped"] > steps / 2 and budget.stats["failures"] == 0
    assert budget.stats["used"]["ipopt"] == 0 and budget.stats["fallbacks"] == 0
    # the shifted guess's solve and at most the braking guess's, each FATROP's count: its limit + 1 (its start)
    assert max(budget.stats["iterations"]) <= 2 * (3 + 1)
    assert budget.reached_goal() and budget.surface_distance().min() > 0.0
    assert capped_as_failure.stats["capped"] == 0 and capped_as_failure.stats["failures"] > steps / 2


def test_a_capped_plan_that_cuts_into_a_disc_is_solved_on_instead_of_braking():
    # session 20: under a budget the brake acted where a solve stopped with its first step still inside a newly
    # forecast mode's disc. In the escort case (a walker fanning out across the robot's way) a budget of 3 brakes on
    # 11 such steps; solved on without the budget, those plans clear the discs and the brake is not needed.
    def run(finish: bool):
        options = MPCOptions(iteration_budget=3, finish_capped_cuts=finish, finish_capped_overrides=False, jit=False)
        return cases.run_case(cases.escort_case(), MPCController(options))

    braking, finishing = run(False), run(True)
    assert braking.stats["finished"] == 0 and braking.stats["infeasible"] >= 5
    assert finishing.stats["finished"] >= 1 and finishing.stats["infeasible"] < braking.stats["infeasible"] / 2
    assert max(finishing.stats["iterations"]) > 2 * (3 + 1)  # the finishing solve ran past the budget
    assert finishing.reached_goal() and np.nanmin(finishing.surface_distance()) > 0.5


def test_a_capped_plan_the_safety_filter_would_override_is_solved_on():
    # session 22: a capped plan can be fine at its first step and still be one the filter overrides (its braking
    # roll-out runs into an agent later). In the wedged case (two people standing across the way) a budget of 2
    # leaves the robot pushing into the gap: the filter overrides it on most steps and it ends touching the pair.
    # Solved on without the budget, those plans are the converged MPC's, which waits and then plans around them.
    def run(finish: bool):
        options = MPCOptions(iteration_budget=2, finish_capped_overrides=finish, jit=False)
        return cases.run_case(cases.wedged_case(), MPCController(options))

    overridden, finishing = run(False), run(True)
    assert overridden.stats["finished_overrides"] == 0 and overridden.stats["safety_overrides"] >= 40
    assert not overridden.reached_goal() and np.nanmin(overridden.surface_distance()) < 0
    assert finishing.stats["finished_overrides"] >= 1
    assert finishing.stats["safety_overrides"] < overridden.stats["safety_overrides"] / 4
    assert finishing.reached_goal() and np.nanmin(finishing.surface_distance()) > 0


def test_the_budget_caps_the_primary_solver_only():
    from dataclasses import replace

    from testbed.bench.mpc import recorded_nlps

    shape, record = recorded_nlps(5, 3, {"jit": False}, seeds=1, solves=3)
    problem = get_problem(replace(shape, iteration_budget=2, solvers=("fatrop", "ipopt")))
    w0, p, lbx, ubx = record[0]
    fatrop, ipopt = problem.solve("fatrop", w0, p, lbx, ubx), problem.solve("ipopt", w0, p, lbx, ubx)
    assert fatrop.ok and fatrop.capped and fatrop.iterations == 2 + 1 and np.isfinite(fatrop.w).all()
    assert ipopt.ok and not ipopt.capped and ipopt.iterations > 2  # the fallback keeps max_iter and converges


def test_bench_budget_reports_each_budget_beside_the_converged_mpc():
    from testbed.bench.mpc import bench_budget

    out = bench_budget((2,), n_agents=5, seeds=1, solves=4, rounds=1, jit=False)
    assert set(out["closed_loop"]) == {"0", "2"} and out["closed_loop"]["0"]["capped_share"] == 0.0
    assert out["closed_loop"]["2"]["capped_share"] > 0.5 and out["closed_loop"]["2"]["iterations_p95"] <= 2 * (2 + 1)
    same = out["same_nlps"]["2"]
    assert 0 < same["capped"] <= same["solves"] and same["first_control_off_p90"] >= same["first_control_off_p50"] > 0
