"""``MPCController``: CasADi MPC tracking a global grid path, avoiding multimodal forecasts.

Per episode (``reset``): the robot-radius-inflated coarse grid, one Dijkstra from the goal,
the reference path from the start and the obstacle-boundary points
(:mod:`testbed.control.global_path`, via :mod:`testbed.control.path_tracking`). The NLP (:mod:`testbed.control.mpc_problem`) is
built once per shape and reused by every episode.

Per step (``act``):

1. project the robot on the reference path; carrots move along it at ``ref_speed_mps``, each
   with the path's direction there (heading cost);
2. fill the fixed agent × mode slots (:mod:`testbed.control.slots`) from the forecast,
   interpolated onto the MPC grid (with ``stage_rows``, each stage's rows go to the slots nearest
   the warm-start plan there; with ``agent_constraint='halfplane'`` each row is a half-plane that
   clears the agent's segment swept over the step, facing the plan, :func:`swept_halfplanes`), and
   the obstacle slots with the boundary points nearest the previous plan;
3. warm-start from the previous solution shifted by one simulation step (interpolated in
   time), solve with the primary solver (FATROP), on failure with the fallback one (IPOPT). A local solver
   stays in the homotopy class of its warm start, and the shifted plan of a robot racing an agent that walks
   its way keeps it racing (docs/history/issue13.md, "Session 13"). So with ``brake_start`` (the default since session 14) a
   braking guess is solved as well when the first solve failed or ended above the braking guess's
   :meth:`MPCProblem.merit` (its objective with the slacks just meeting the rows), and the lower objective
   wins. Where the way is clear the shifted plan's objective is far below a standing robot's, so most steps
   solve once. FATROP stops at ``iteration_budget`` iterations (15; a real-time MPC, since session 21) and a capped
   plan is used as it stands, unless its first step cuts into a disc (``finish_capped_cuts``) or, opt-in, the
   safety filter (step 5) would override its command (``finish_capped_overrides``, session 22): then it is solved
   on without the budget;
4. if both fail, the solve is late (over ``time_budget_s``) or the first MPC step cannot keep
   the agents' discs apart (``infeasible_slack_m``), brake along the previous plan: decelerate
   at the acceleration limit with the previous plan's turn rate. Counted in ``stats``;
5. pass the command through the passive-safety filter (:mod:`testbed.control.safety`): if, after
   it, the robot could not brake clear of every forecast mode above ``safety_probability_floor``,
   an evasive manoeuvre is sent instead (``stats['safety_overrides']``; a fallback step).

Solver choice (``bench_mpc``, 2-core dev box shared with other jobs, N = 16 × 0.3 s, warm
started, 30 closed-loop solves per row): with 10 agents × 3 modes FATROP took p50 3.9 ms /
p95 8.2 ms (8.7 iterations) against IPOPT's 37 / 54 ms (15.8 iterations); FATROP is 3–10×
faster in every configuration, so it is the default and IPOPT (general sparse KKT with MUMPS,
slower but robust) is the fallback solver. The default is 20 agents × 3 modes through 12 disc rows per
stage (session 10): faster than the earlier 10 × 3 with a row per slot in every bench crowd; a dense crowd
costs iterations, not the slots (docs/history/solve_times.md, session 10). Half-plane rows are faster still, but
were not adopted (session 9). ``jit=True`` compiles the NLP's functions to C (cached on disk per shape):
the same solutions in ~0.6-0.7× the solve time (session 11); on by default since session 12.

The command sent for the next simulation step is (v, ω) of the plan after ``dt_s``:
``v_0 + a_0·dt_s``, ``ω_0 + α_0·dt_s``. All solves run in a frame centred on the robot's
position (better conditioning far from the image origin).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from testbed.control.base import ControlObservation, ControllerStats, Forecast
from testbed.control.path_tracking import PathTracking
from testbed.control.mpc_options import MPCOptions
from testbed.control.halfplanes import swept_halfplanes
from testbed.control.mpc_problem import WEIGHT_NAMES, MPCProblem, ProblemShape, SolveResult, get_problem
from testbed.control.rollout import rollout
from testbed.control.safety import SafetyFilter
from testbed.control.slots import PARK_OFFSET_M, AgentSlots, fill_agent_slots, stage_order, take_stage_rows
from testbed.scenario.spec import RobotLimits

if TYPE_CHECKING:
    from testbed.scenario.spec import Scenario
    from testbed.world.scene import Scene

__all__ = ["MPCController", "MPCOptions"]


class MPCController(PathTracking):
    """Model-predictive controller; see the module docstring. ``stats`` reports solve times and fallbacks."""

    name = "mpc"

    def __init__(self, options: MPCOptions | None = None, **overrides: Any):
        base = options or MPCOptions()
        self.options = MPCOptions.from_dict({**_asdict(base), **overrides}) if overrides else base
        o = self.options
        solvers = (o.solver,) + ((o.fallback_solver,) if o.fallback_solver not in ("none", o.solver) else ())
        self.shape = ProblemShape(o.horizon_steps, o.step_s, o.agent_rows, o.static_slots, solvers, o.max_iter, o.tol,
                                  o.agent_constraint, o.jit, o.iteration_budget)
        self.t_s = o.step_s * np.arange(1, o.horizon_steps + 1)
        self._problem: MPCProblem | None = None
        self._finishing: MPCProblem | None = None
        self.limits = RobotLimits()
        self.dt_s = 0.1
        self._init_path_tracking()
        self.safety = SafetyFilter.from_options(o)
        self._tracker = self.safety.tracker()
        self._reset_state()

    # ---------------------------------------------------------------- episode
    def reset(self, scenario: "Scenario", scene: "Scene") -> None:
        o = self.options
        self.problem  # build (or fetch from the cache) before the first step
        if o.iteration_budget and (o.finish_capped_cuts or o.finish_capped_overrides):
            self.finishing_problem
        self.limits = scenario.robot
        self.dt_s = float(scenario.dt_s)
        self.goal = np.asarray(scenario.goal, dtype=float)
        self._lbx, self._ubx = self.problem.bounds(self.limits)
        self._reset_path(scenario, scene)
        self._weights = np.array([getattr(o, n) for n in WEIGHT_NAMES], dtype=float)
        self._reset_state()
        self._stats["path_found"] = self.path.found
        self._stats["path_length_m"] = self.path.length_m

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_problem"] = state["_finishing"] = None  # CasADi solvers stay in-process; rebuilt (cached) on use
        return state

    @property
    def problem(self) -> MPCProblem:
        if self._problem is None:
            self._problem = get_problem(self.shape)
        return self._problem

    @property
    def finishing_problem(self) -> MPCProblem:
        """The same NLP without the iteration budget (``finish_capped_cuts``): cached apart, built on first use."""
        if self._finishing is None:
            self._finishing = get_problem(replace(self.shape, iteration_budget=0))
        return self._finishing

    def _reset_state(self) -> None:
        self._tracker.reset()
        self._prev: np.ndarray | None = None  # last successful solution (world frame), decision vector
        self._cold_next = False  # after a failed solve, the next one starts from a cold guess
        self._prev_time = 0.0
        self.last_plan: np.ndarray | None = None  # [N+1, 5] world-frame states of the last plan
        self.last_slots: AgentSlots | None = None
        self._stats: dict[str, Any] = {
            "solver": self.options.solver,
            "fallback_solver": self.options.fallback_solver,
            "solve_times_ms": [],
            "iterations": [],
            "steps": 0,
            "failures": 0,
            "rescues": 0,
            "fallbacks": 0,
            "infeasible": 0,
            "over_budget": 0,
            "reroutes": 0,
            "detours": 0,
            "safety_overrides": 0,
            "fallback_steps": 0,
            "brake_solves": 0,
            "brake_starts": 0,
            "capped": 0,
            "finished": 0,
            "finished_overrides": 0,
            "used": {"fatrop": 0, "ipopt": 0, "brake": 0},
            "build_s": self._problem.build_s if self._problem else None,
        }

    @property
    def stats(self) -> dict[str, Any]:
        """Solve times (ms, per step, all solver calls together) and their p50/p95/max, iterations, failures of the
        first solve, rescues (by the braking guess's solve or the fallback solver), brake fallbacks (with the infeasible
        and over-budget ones among them), the fallback rate, ``used``: how many steps' commands came from each solver
        or from the brake, and with ``brake_start`` the second solves from the braking guess (``brake_solves``) and how
        many of them won (``brake_starts``), and with an ``iteration_budget`` the steps whose plan was a capped
        iterate (``capped``) and the capped plans solved on (``finished``: as they cut in, or, ``finished_overrides``,
        as the safety filter would override them)."""
        s = dict(self._stats)
        s["solve_times_ms"] = list(s["solve_times_ms"])
        s["used"] = dict(s["used"])
        s["iterations"] = list(s["iterations"])
        s["fallback_rate"] = s["fallbacks"] / s["steps"] if s["steps"] else 0.0
        times = np.asarray(s["solve_times_ms"])
        for q, key in ((50, "p50"), (95, "p95")):
            s[f"solve_ms_{key}"] = float(np.percentile(times, q)) if times.size else None
        s["solve_ms_max"] = float(times.max()) if times.size else None
        return s

    def episode_stats(self) -> ControllerStats:
        """Counts since the last reset (the ReportsStats protocol); ``fallback_steps`` counts the steps
        whose command was not the solver's: brake fallbacks and safety-filter overrides."""
        st = self._stats
        return ControllerStats(st["steps"], st["fallback_steps"], st["failures"], st["infeasible"])

    def planned_states(self) -> np.ndarray | None:
        """[N+1, 5] world-frame states of the last successful plan (the ReportsPlan protocol)."""
        return self.last_plan

    # ---------------------------------------------------------------- step
    def act(self, observation: ControlObservation, forecast: Forecast) -> tuple[float, float]:
        """The MPC's command, checked by the passive-safety filter (an override counts as a fallback step)."""
        braked = self._stats["fallbacks"]
        if self.path is not None and self._detour_if_stuck(observation):
            self._cold_next = True  # the shifted old plan heads into the blockage: start on the detour
        seen = self._tracker.update(observation, self.dt_s)  # (first sight, jitter): once per step
        checked: dict[tuple[float, float], tuple[tuple[float, float], str]] = {}

        def filtered(cmd: tuple[float, float]) -> tuple[tuple[float, float], str]:
            if cmd not in checked:  # a capped plan's command checked in the solve is not checked again
                checked[cmd] = self.safety.filter(cmd, observation, forecast, self.limits, self.dt_s, *seen)
            return checked[cmd]

        command = self._solve_step(observation, forecast, lambda cmd: bool(filtered(cmd)[1]))
        command, override = filtered(command)
        self._stats["safety_overrides"] += bool(override)
        self._stats["fallback_steps"] += bool(override) or self._stats["fallbacks"] > braked
        return command

    def _solve_step(self, observation: ControlObservation, forecast: Forecast,
                    overridden: Callable[[tuple[float, float]], bool]) -> tuple[float, float]:
        if self.path is None:
            raise RuntimeError("MPCController.act called before reset(scenario, scene)")
        o, prob = self.options, self.problem
        robot = np.asarray(observation.robot, dtype=float)
        origin = robot[:2].copy()
        self._stats["steps"] += 1

        carrot_s = self._carrots(robot[:2])
        carrot = self.path.sample(carrot_s) - origin
        heading = self.path.tangent(carrot_s)
        slots = fill_agent_slots(
            robot[:2], observation, forecast, self.t_s, o.agent_slots, o.max_modes, o.consider_radius_m,
            o.min_mode_probability, self.limits.radius_m, o.safety_margin_m, self.limits.v_max_mps, o.mode_selection,
        )  # fmt: skip
        self.last_slots = slots
        context = (robot, origin, carrot, heading, slots)
        shifted = self._nlp_from(self._guess(robot, observation.time_s, carrot_s), *context)
        calls, sol = self._solve(shifted, context, overridden)
        if not calls[0].ok:
            self._stats["failures"] += 1
            self._stats["rescues"] += sol.ok
        elapsed = sum(r.seconds for r in calls)
        self._stats["solve_times_ms"].append(1e3 * elapsed)
        self._stats["iterations"].append(sum(max(r.iterations, 0) for r in calls))

        if sol.ok:
            self._stats["capped"] += sol.capped
            infeasible = self._cuts_in(sol.w, context)
            w = sol.w.copy()
            w[prob.x_idx[:, 0]] += origin[0]
            w[prob.x_idx[:, 1]] += origin[1]
            late = elapsed > o.time_budget_s
            self._prev, self._prev_time = w, observation.time_s  # even a late/infeasible plan warm-starts the next step
            self._cold_next = False
            self.last_plan = w[prob.x_idx]
            if not (infeasible or late):
                self._stats["used"][sol.solver] += 1
                return self._first_command(w, robot)
            self._stats["infeasible" if infeasible else "over_budget"] += 1
        else:
            self._cold_next = True  # keep the last good plan for braking, but warm-start the next solve cold
        self._stats["fallbacks"] += 1
        self._stats["used"]["brake"] += 1
        return self._brake(robot, observation.time_s)

    def _solve(self, nlp: tuple[np.ndarray, np.ndarray], context: tuple,
               overridden: Callable[[tuple[float, float]], bool]) -> tuple[list[SolveResult], SolveResult]:
        """(every solver call of the step, the one whose plan is used); module docstring, step 3. ``nlp`` is (w0, p)
        of the shifted (or cold) guess, ``context`` the step's (robot, origin, carrot, heading, slots). With
        ``brake_start``, the braking guess is solved too when the first solve failed or ended above what the braking
        guess scores as it stands (its merit); the lower objective is kept. A capped plan that cuts in
        (``finish_capped_cuts``) or whose command the safety filter would override (``overridden``,
        ``finish_capped_overrides``) is then solved on without the budget."""
        o, prob = self.options, self.problem
        w0, p = nlp
        calls = [prob.solve(o.solver, w0, p, self._lbx, self._ubx)]
        sol, p_sol = calls[0], p
        if o.brake_start and not (self._prev is None or self._cold_next):
            w0_brake, p_brake = self._nlp_from(self._brake_guess(context[0]), *context)
            if not sol.ok or sol.f > prob.merit(w0_brake, p_brake):
                self._stats["brake_solves"] += 1
                calls.append(prob.solve(o.solver, w0_brake, p_brake, self._lbx, self._ubx))
                if calls[-1].ok and not (sol.ok and sol.f <= calls[-1].f):
                    sol, p_sol = calls[-1], p_brake
                    self._stats["brake_starts"] += 1
        if not sol.ok and o.fallback_solver not in ("none", o.solver):
            calls.append(prob.solve(o.fallback_solver, w0, p, self._lbx, self._ubx))
            sol = calls[-1]
        cuts = sol.capped and o.finish_capped_cuts and self._cuts_in(sol.w, context)
        if cuts or sol.capped and o.finish_capped_overrides and overridden(self._first_command(sol.w, context[0])):
            self._stats["finished"] += 1
            self._stats["finished_overrides"] += not cuts
            calls.append(self.finishing_problem.solve(o.solver, sol.w, p_sol, self._lbx, self._ubx))
            sol = calls[-1] if calls[-1].ok else sol
        return calls, sol

    def _first_command(self, w: np.ndarray, robot: np.ndarray) -> tuple[float, float]:
        """The command (v, ω) plan ``w`` sends for the next simulation step: its first accelerations applied."""
        a0, alpha0 = w[self.problem.acc_idx[0]]
        return self._command(robot, robot[3] + a0 * self.dt_s, robot[4] + alpha0 * self.dt_s)

    def _cuts_in(self, w: np.ndarray, context: tuple) -> bool:
        """Whether solve-frame plan ``w``'s first step cuts deeper into a likely disc (:func:`_cuts_deeper`)."""
        robot, origin, slots = context[0], context[1], context[4]
        return _cuts_deeper(w[self.problem.x_idx[1, :2]] + origin, robot[:2], slots, self.options.infeasible_slack_m)

    # ---------------------------------------------------------------- helpers
    def _nlp_from(self, guess: np.ndarray, robot: np.ndarray, origin: np.ndarray, carrot: np.ndarray,
                  heading: np.ndarray, slots: AgentSlots) -> tuple[np.ndarray, np.ndarray]:
        """(w0, p) in the solve frame for the world-frame ``guess``: its rows and obstacle points chosen along it."""
        o, prob = self.options, self.problem
        plan_xy = guess[prob.x_idx[:, :2]]
        static = self.obstacles.nearest_to(np.vstack([robot[None, :2], plan_xy]), o.static_slots, radius_m=3.0)
        static_all = np.full((o.static_slots, 2), PARK_OFFSET_M) + origin
        static_all[: len(static)] = static
        return self._to_local(guess, origin), self._params(robot, origin, carrot, heading, slots, plan_xy, static_all)

    def _brake_guess(self, robot: np.ndarray) -> np.ndarray:
        """World-frame initial guess that brakes at the acceleration limit and eases ω to 0 (``rollout`` on the MPC
        grid), then stands."""
        prob, o = self.problem, self.options
        states = rollout(robot[:5], np.zeros(o.horizon_steps), np.zeros(o.horizon_steps), self.limits, o.step_s)[0]
        states[:, 2] = robot[2] + np.concatenate([[0.0], np.cumsum(np.angle(np.exp(1j * np.diff(states[:, 2]))))])
        w = np.zeros(prob.n_w)
        w[prob.x_idx] = states
        w[prob.acc_idx] = np.diff(states[:, 3:5], axis=0) / o.step_s
        return w

    def _params(self, robot: np.ndarray, origin: np.ndarray, carrot: np.ndarray, heading: np.ndarray,
                slots: AgentSlots, plan_xy: np.ndarray, static_all: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector (solve frame: ``origin`` at 0); with ``stage_rows`` the agent rows
        are filled per stage from the slots nearest the warm-start plan ``plan_xy`` [N+1, 2] (world)."""
        o = self.options
        positions, normals = slots.positions, None
        if o.agent_constraint == "halfplane":
            positions, normals = swept_halfplanes(slots.positions, slots.clearance_m, plan_xy[1:], robot[:2])
        rows = (positions, slots.clearance_m, slots.weight)
        if o.agent_rows < o.agent_slots:
            order = stage_order(slots, plan_xy[1:], o.agent_rows)
            rows = (take_stage_rows(order, positions), slots.clearance_m[order], slots.weight[order])
            normals = None if normals is None else take_stage_rows(order, normals)
        x_init = np.concatenate([[0.0, 0.0], robot[2:5]])
        return self.problem.pack_params(
            x_init, carrot, heading, rows[0] - origin, rows[1], rows[2], static_all - origin,
            self.limits.radius_m + o.static_margin_m, self._weights, normals,
        )  # fmt: skip

    def _guess(self, robot: np.ndarray, time_s: float, carrot_s: np.ndarray) -> np.ndarray:
        """World-frame initial guess: the previous solution shifted in time, else the carrots (cold)."""
        prob, n, o = self.problem, self.options.horizon_steps, self.options
        w = np.zeros(prob.n_w)
        t_nodes = o.step_s * np.arange(n + 1)
        if self._prev is not None and not self._cold_next:
            shift = time_s - self._prev_time
            prev = self._prev
            tq = np.clip(t_nodes + shift, 0.0, t_nodes[-1])
            states = np.stack([np.interp(tq, t_nodes, prev[prob.x_idx[:, i]]) for i in range(5)], axis=1)
            acc_t = t_nodes[:-1]
            tq_u = np.clip(acc_t + shift, 0.0, acc_t[-1])
            acc = np.stack([np.interp(tq_u, acc_t, prev[prob.acc_idx[:, i]]) for i in range(2)], axis=1)
            # keep heading continuous with the measured one
            states[:, 2] += 2 * np.pi * np.round((robot[2] - states[0, 2]) / (2 * np.pi))
            states[0] = robot[:5]
        else:  # cold: on the carrots, facing along the path, at the carrot speed
            states = np.zeros((n + 1, 5))
            states[0] = robot[:5]
            s_k = carrot_s
            states[1:, :2] = self.path.sample(s_k)
            tangent = self.path.tangent(s_k)
            th = np.arctan2(tangent[:, 1], tangent[:, 0])
            states[1:, 2] = th + 2 * np.pi * np.round((robot[2] - th) / (2 * np.pi))
            states[1:, 3] = np.clip(np.diff(np.concatenate([[0.0], s_k - s_k[0]])) / o.step_s, self.limits.v_min_mps, self.limits.v_max_mps)
            acc = np.zeros((n, 2))
        w[prob.x_idx] = states
        w[prob.acc_idx] = acc
        return w

    def _to_local(self, w_world: np.ndarray, origin: np.ndarray) -> np.ndarray:
        w = w_world.copy()
        w[self.problem.x_idx[:, 0]] -= origin[0]
        w[self.problem.x_idx[:, 1]] -= origin[1]
        return w

    def _command(self, robot: np.ndarray, v: float, omega: float) -> tuple[float, float]:
        lim = self.limits
        return float(np.clip(v, lim.v_min_mps, lim.v_max_mps)), float(np.clip(omega, -lim.omega_max_radps, lim.omega_max_radps))

    def _brake(self, robot: np.ndarray, time_s: float) -> tuple[float, float]:
        """Decelerate at the limit, turning as the previous plan did at this time (or easing ω to 0)."""
        v = max(self.limits.v_min_mps, robot[3] - self.limits.accel_max_mps2 * self.dt_s)
        if self._prev is not None:
            t_nodes = self.options.step_s * np.arange(self.options.horizon_steps + 1)
            omega = float(np.interp(time_s + self.dt_s - self._prev_time, t_nodes, self._prev[self.problem.x_idx[:, 4]]))
        else:
            omega = robot[4] - np.sign(robot[4]) * min(abs(robot[4]), self.limits.alpha_max_radps2 * self.dt_s)
        return self._command(robot, v, omega)


def _cuts_deeper(p1: np.ndarray, robot_xy: np.ndarray, slots: AgentSlots, slack_m: float) -> bool:
    """An infeasible plan: its first step cuts into a likely mode's disc by more than ``slack_m`` and
    deeper than the robot already is (a robot inside the clearance may still move out of it)."""
    return _first_step_violation(p1, slots) > max(slack_m, _first_step_violation(robot_xy, slots) + 1e-3)


def _first_step_violation(p1: np.ndarray, slots: AgentSlots) -> float:
    """Largest disc-clearance violation (m) at MPC step 1 over the slots of likely modes (weight >= 0.5)."""
    likely = (slots.agent >= 0) & (slots.weight >= 0.5)
    if not likely.any():
        return 0.0
    d = np.linalg.norm(slots.positions[likely, 0] - p1[None], axis=1)
    return float(np.max(slots.clearance_m[likely] - d))


def _asdict(options: MPCOptions) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(options)
