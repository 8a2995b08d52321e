"""MPC solve-time benchmark (``testbed bench --mpc``) and the bimodal-case figure.

``bench_mpc`` builds the MPC for each agents × modes configuration (slots = agents × modes,
all of them occupied) and each solver, drives a short closed loop through a crossing crowd
whose every agent has ``modes`` predicted futures (constant velocity, fanned out by ±0.35 rad),
and reports the per-step solve-time percentiles, iterations and the failure/fallback rates.
Solver fallback is off inside the benchmark, so each row measures one solver alone.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import replace
from typing import Any, Iterable

import numpy as np

from testbed.control.base import Forecast
from testbed.runs.cases import AGENT_RADIUS_M, FORECAST_DT_S, FORECAST_STEPS, Case, bimodal_case, plaza_scene, run_case
from testbed.control.mpc import MPCController
from testbed.control.mpc_options import MPCOptions
from testbed.control.mpc_problem import MPCProblem, ProblemShape, SolveResult, get_problem
from testbed.scenario.spec import RobotLimits
from testbed.scenario.spec import Scenario


class _FanCase(Case):
    """``n_agents`` walkers crossing the robot's route; each predicted by ``n_modes`` fanned CV modes."""

    def __init__(self, n_agents: int, n_modes: int, seed: int):
        rng = np.random.default_rng(seed)
        self.n_modes = n_modes
        starts = np.stack([rng.uniform(5.0, 15.0, n_agents), rng.uniform(4.0, 16.0, n_agents)], 1)
        ang = rng.uniform(0, 2 * np.pi, n_agents)
        self.vel = 1.0 * np.stack([np.cos(ang), np.sin(ang)], 1)
        self.starts = starts
        truth = [self._walker(i) for i in range(n_agents)]
        sc = Scenario("bench", "plaza", "synthetic", robot_start=(2.0, 10.0, 0.0), goal=(18.0, 10.0), robot=RobotLimits())
        super().__init__("bench", plaza_scene(), sc, truth, prediction="fan", duration_s=10.0)

    def _walker(self, i: int):
        def at(t):
            return self.starts[i] + np.asarray(t, float)[..., None] * self.vel[i]

        return at

    def forecast(self, t_issue: float) -> Forecast:
        m, k = len(self.truth), self.n_modes
        tau = FORECAST_DT_S * np.arange(FORECAST_STEPS + 1)
        fan = np.linspace(-0.35, 0.35, k) if k > 1 else np.zeros(1)
        traj = np.zeros((m, k, FORECAST_STEPS + 1, 2))
        for i in range(m):
            pos = self.truth[i](t_issue)
            for j, a in enumerate(fan):
                c, s = np.cos(a), np.sin(a)
                v = np.array([c * self.vel[i, 0] - s * self.vel[i, 1], s * self.vel[i, 0] + c * self.vel[i, 1]])
                traj[i, j] = pos[None] + tau[:, None] * v[None]
        probs = np.exp(-np.abs(fan) * 3.0)[None].repeat(m, 0)
        probs /= probs.sum(1, keepdims=True)
        return Forecast(traj, probs, np.full(m, AGENT_RADIUS_M), np.ones(m, bool), 0.0, FORECAST_DT_S)


def _bench_options(n_agents: int, n_modes: int, solver: str, options: dict) -> MPCOptions:
    """The bench's MPC: one solver alone (no fallback), every slot filled, and the row's own agents × modes;
    uncompiled unless ``options`` says ``jit`` (the table's ~30 shapes would each compile once; ``bench_jit`` times
    the default shape both ways), and solved to convergence unless ``options`` sets an ``iteration_budget``
    (``bench_budget`` times the default budget against convergence)."""
    return MPCOptions.from_dict({"fallback_solver": "none", "time_budget_s": 10.0, "min_mode_probability": 0.0,
                                 "consider_radius_m": 1e3, "jit": False, "iteration_budget": 0, **options,
                                 "max_agents": n_agents, "max_modes": n_modes, "solver": solver})


class _RecordingProblem:
    """An ``MPCProblem`` that keeps every solve's inputs (w0, p, lbx, ubx), to solve them again elsewhere."""

    def __init__(self, problem: MPCProblem, record: list):
        self._problem, self._record = problem, record

    def __getattr__(self, name: str) -> Any:
        return getattr(self._problem, name)

    def solve(self, solver: str, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> SolveResult:
        self._record.append((w0.copy(), p.copy(), lbx.copy(), ubx.copy()))
        return self._problem.solve(solver, w0, p, lbx, ubx)


def solver_run(n_agents: int, n_modes: int, solver: str, solves: int, seed: int, options: dict,
               crowd: int | None = None, record: list | None = None) -> tuple[dict[str, Any], float]:
    """``solves`` closed-loop steps of one MPC in the bench's crowd of ``crowd`` walkers (default ``n_agents``):
    the controller's raw stats (``solve_times_ms``, ``iterations``, ...) and the NLP's build time in seconds.
    ``record``: a list that receives every solve's (w0, p, lbx, ubx)."""
    ctrl = MPCController(_bench_options(n_agents, n_modes, solver, options))
    t0 = time.perf_counter()
    ctrl.problem  # noqa: B018 - build outside the timed solves
    build_s = time.perf_counter() - t0
    if record is not None:
        ctrl._problem = _RecordingProblem(ctrl.problem, record)
    case = _FanCase(crowd or n_agents, n_modes, seed)
    case.duration_s = solves * case.scenario.dt_s
    return run_case(case, ctrl).stats, build_s


def recorded_nlps(n_agents: int, n_modes: int, options: dict, seeds: int = 2, solves: int = 30
                  ) -> tuple[ProblemShape, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    """The FATROP MPC's shape and the inputs (w0, p, lbx, ubx) of its closed-loop solves in the bench crowd, seeds
    0..``seeds``-1: the same NLPs to solve again with another build of the shape (``bench_jit``,
    docs/bench/fatrop_profile.py)."""
    record: list = []
    for seed in range(seeds):
        solver_run(n_agents, n_modes, "fatrop", solves, seed, options, record=record)
    return MPCController(_bench_options(n_agents, n_modes, "fatrop", options)).shape, record


def bench_jit(n_agents: int = 20, n_modes: int = 3, stage_rows: int = 12, seeds: int = 2, solves: int = 30,
              repeats: int = 5) -> dict[str, Any]:
    """The JIT-compiled FATROP against the uncompiled one on the very same NLPs (``recorded_nlps``): each is solved
    ``repeats`` times by both, interleaved, and its median time kept. Returns p50 / p95 of both, the median per-solve
    ratio, whether every solution was identical, and the compiled solver's load-or-compile time (its cache file is
    reused across runs)."""
    shape, record = recorded_nlps(n_agents, n_modes, {"stage_rows": stage_rows}, seeds, solves)
    plain = get_problem(shape)
    t0 = time.perf_counter()
    compiled = get_problem(replace(shape, jit=True))
    build_s = time.perf_counter() - t0
    t_plain, t_jit, same = [], [], True
    for w0, p, lbx, ubx in record:
        runs = [(plain.solve("fatrop", w0, p, lbx, ubx), compiled.solve("fatrop", w0, p, lbx, ubx)) for _ in range(repeats)]
        t_plain.append(1e3 * float(np.median([a.seconds for a, _ in runs])))
        t_jit.append(1e3 * float(np.median([b.seconds for _, b in runs])))
        same &= bool(np.array_equal(runs[0][0].w, runs[0][1].w, equal_nan=True))
    a, b = np.asarray(t_plain), np.asarray(t_jit)
    return {"agents": n_agents, "modes": n_modes, "stage_rows": stage_rows, "solves": len(record),
            "plain_p50_ms": float(np.percentile(a, 50)), "plain_p95_ms": float(np.percentile(a, 95)),
            "jit_p50_ms": float(np.percentile(b, 50)), "jit_p95_ms": float(np.percentile(b, 95)),
            "ratio_median": float(np.median(b / a)), "identical": same, "jit_build_s": round(build_s, 2),
            "jit_file": str(compiled.jit_file) if compiled.jit_file else None}


def bench_budget(budgets: Iterable[int] = (15, 20), n_agents: int = 20, n_modes: int = 3, seeds: int = 2,
                 solves: int = 30, rounds: int = 2, jit: bool = True) -> dict[str, Any]:
    """The real-time MPC (``MPCOptions.iteration_budget``) against solving to convergence, compiled, in the bench
    crowd. ``closed_loop``: per-step solve times of each budget (0 = converged), the configurations interleaved
    ``rounds`` times over ``seeds`` crowds so a change of the box's speed hits them alike. ``same_nlps``: the
    converged MPC's own NLPs solved again under each budget, and how far a capped solve's first control (a, α)
    lies from the converged one's: what the budget gives up, on identical inputs. ``jit``: compiled (the default
    MPC's build; each budget is a shape of its own, compiled once per machine). A budget's steps include the capped
    plans solved on because they cut in (``finish_capped_cuts``, on by default; ``finished_share``), and
    ``infeasible_share`` counts the steps the brake still took for a plan that cut in."""
    budgets, shares = [0, *budgets], ("capped", "finished", "infeasible")
    steps: dict[int, dict[str, list]] = {b: {"ms": [], "iterations": []} | {k: [] for k in shares} for b in budgets}
    for _ in range(rounds):
        for b in budgets:
            for seed in range(seeds):
                st, _ = solver_run(n_agents, n_modes, "fatrop", solves, seed, {"jit": jit, "iteration_budget": b})
                steps[b]["ms"] += st["solve_times_ms"]
                steps[b]["iterations"] += st["iterations"]
                for key in shares:
                    steps[b][key].append(st[key])
    closed = {str(b): _times(v["ms"]) | {"iterations_p95": float(np.percentile(v["iterations"], 95))}
              | {f"{key}_share": sum(v[key]) / len(v["ms"]) for key in shares} for b, v in steps.items()}
    shape, record = recorded_nlps(n_agents, n_modes, {"jit": jit}, seeds, solves)
    converged = get_problem(shape)
    same = {}
    for b in budgets[1:]:
        capped_problem = get_problem(replace(shape, iteration_budget=b))
        off = []
        for w0, p, lbx, ubx in record:
            full, cut = converged.solve("fatrop", w0, p, lbx, ubx), capped_problem.solve("fatrop", w0, p, lbx, ubx)
            if cut.capped and full.ok:
                off.append(float(np.max(np.abs(cut.w[converged.acc_idx[0]] - full.w[converged.acc_idx[0]]))))
        same[str(b)] = {"solves": len(record), "capped": len(off),
                        "first_control_off_p50": float(np.median(off)) if off else 0.0,
                        "first_control_off_p90": float(np.percentile(off, 90)) if off else 0.0}
    return {"agents": n_agents, "modes": n_modes, "steps_per_config": seeds * solves * rounds,
            "closed_loop": closed, "same_nlps": same}


def _bench_solver(n_agents: int, n_modes: int, solver: str, solves: int, seed: int, options: dict,
                  crowd: int | None = None) -> dict[str, Any]:
    """One MPC row: solver time per step (the NLP solve alone)."""
    st, build_s = solver_run(n_agents, n_modes, solver, solves, seed, options, crowd)
    return _times(st["solve_times_ms"]) | {
        "mean_iter": float(np.mean(st["iterations"])), "failure_rate": st["failures"] / max(st["steps"], 1),
        "fallback_rate": float(st["fallback_rate"]), "build_s": round(build_s, 3)}


def _bench_sampling(n_agents: int, n_modes: int, solver: str, solves: int, seed: int, options: dict) -> dict[str, Any]:
    """One sampling-MPC row: the whole ``act`` per step (slots, roll-outs, costs, safety filter);
    ``mean_iter`` is the number of samples."""
    from testbed.control.sampling import SamplingController, SamplingOptions

    ctrl = SamplingController(SamplingOptions(max_agents=n_agents, max_modes=n_modes, min_mode_probability=0.0,
                                              consider_radius_m=1e3))
    case = _FanCase(n_agents, n_modes, seed)
    case.duration_s = solves * case.scenario.dt_s
    st = run_case(case, ctrl).stats
    return _times(st["step_ms"]) | {"mean_iter": float(ctrl.options.samples), "failure_rate": 0.0,
                                    "fallback_rate": st["fallback_steps"] / max(st["steps"], 1), "build_s": 0.0}


def _times(ms: list[float]) -> dict[str, Any]:
    t = np.asarray(ms, float)
    return {"solves": int(t.size), "p50_ms": float(np.percentile(t, 50)), "p95_ms": float(np.percentile(t, 95)),
            "max_ms": float(t.max())}


def _config_rows(n_agents: int, n_modes: int, solver: str, solves: int, seed: int, stage_rows: Iterable[int],
                 constraints: Iterable[str], small_mpc_agents: int, options: dict) -> list[dict[str, Any]]:
    """The rows of one agents × modes × solver configuration: each NLP variant (rows per stage × form), and an
    MPC of ``small_mpc_agents`` agents (a disc row per slot) in the same crowd where that crowd has more walkers."""
    rows = []
    nlp_variants = [(c, n) for c in constraints for n in stage_rows if not n or n < n_agents * n_modes]
    for form, n_rows in [("-", 0)] if solver == "sampling" else nlp_variants:
        bench = _bench_sampling if solver == "sampling" else _bench_solver
        variant = {} if solver == "sampling" else {"stage_rows": n_rows, "agent_constraint": form}
        rows.append({"agents": n_agents, "crowd": n_agents, "modes": n_modes, "solver": solver,
                     "slots": n_agents * n_modes, "stage_rows": n_rows, "constraint": form,
                     **bench(n_agents, n_modes, solver, solves, seed, {**options, **variant})})
    if 0 < small_mpc_agents < n_agents and solver != "sampling":
        small = {**options, "stage_rows": 0, "agent_constraint": "disc"}
        rows.append({"agents": small_mpc_agents, "crowd": n_agents, "modes": n_modes, "solver": solver,
                     "slots": small_mpc_agents * n_modes, "stage_rows": 0, "constraint": "disc",
                     **_bench_solver(small_mpc_agents, n_modes, solver, solves, seed, small, crowd=n_agents)})
    return rows


def bench_mpc(
    agents: Iterable[int] = (1, 5, 10, 20),
    modes: Iterable[int] = (1, 3, 5),
    solvers: Iterable[str] = ("fatrop", "ipopt", "sampling"),
    solves: int = 30,
    quick: bool = False,
    seed: int = 0,
    stage_rows: Iterable[int] = (0, 12, 30),
    constraints: Iterable[str] = ("disc", "halfplane"),
    small_mpc_agents: int = 10,
    **options: Any,
) -> dict[str, Any]:
    """Solve times (ms) per agents × modes × solver; JSON-serialisable.

    Args:
        agents, modes: the grid of configurations (slots = agents × modes).
        solvers: solvers to time (each alone, no solver fallback); ``sampling`` times the sampling MPC
            (``testbed.control.sampling``) on the same crowd, its whole ``act`` per step.
        solves: closed-loop steps (= solves) per configuration; ``quick`` caps it at 10 and the
            grid at agents (1, 10) × modes (1, 3).
        seed: seeds the crowd.
        stage_rows: ``MPCOptions.stage_rows`` values to time for the NLP solvers (0: a row per slot);
            a value is skipped where the configuration has no more slots than rows.
        constraints: ``MPCOptions.agent_constraint`` forms to time for the NLP solvers.
        small_mpc_agents: also time an MPC of this many agents (a disc row per slot: the 10 × 3 default before
            session 10) in every crowd of more walkers (0: never). A denser crowd makes more rows active, so
            this row tells the cost of the crowd from the cost of the slots.
        options: further ``MPCOptions`` overrides (e.g. ``horizon_steps=15``).

    Returns:
        ``{"configs": [{agents, crowd, modes, solver, slots, stage_rows, constraint, solves, p50_ms, p95_ms, max_ms, mean_iter,
        failure_rate, fallback_rate, build_s}], "machine": {...}, "options": {...}, "total_s"}``.
    """
    t_start = time.perf_counter()
    agents, modes, solvers = list(agents), list(modes), list(solvers)
    if quick:
        agents = [a for a in agents if a in (1, 10)] or agents[:1]
        modes = [m for m in modes if m in (1, 3)] or modes[:1]
        solves = min(solves, 10)
    rows = [row for n_agents in agents for n_modes in modes for solver in solvers
            for row in _config_rows(n_agents, n_modes, solver, solves, seed, stage_rows, constraints,
                                    small_mpc_agents, options)]
    base = MPCOptions.from_dict(options)
    return {
        "configs": rows,
        "options": {"horizon_steps": base.horizon_steps, "step_s": base.step_s, "static_slots": base.static_slots, "max_iter": base.max_iter, "tol": base.tol},
        "machine": {"cpu_count": os.cpu_count(), "processor": platform.processor() or platform.machine(), "python": platform.python_version()},
        "total_s": round(time.perf_counter() - t_start, 2),
    }


def format_bench(result: dict[str, Any]) -> str:
    """A plain-text table of ``bench_mpc``'s result."""
    lines = [f"{'agents':>6} {'crowd':>5} {'modes':>5} {'solver':>7} {'rows':>4} {'form':>9} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7} {'iter':>5} {'fail':>5} {'fallb':>5}"]
    for r in result["configs"]:
        lines.append(
            f"{r['agents']:>6} {r.get('crowd', r['agents']):>5} {r['modes']:>5} {r['solver']:>7} {r.get('stage_rows', 0) or '-':>4} {r.get('constraint', '-'):>9} "
            f"{r['p50_ms']:7.1f} {r['p95_ms']:7.1f} {r['max_ms']:7.1f} "
            f"{r['mean_iter']:5.1f} {r['failure_rate']:5.2f} {r['fallback_rate']:5.2f}"
        )
    return "\n".join(lines)


def render_bimodal_case(out_png: str, probabilities: tuple[float, ...] = (0.5, 0.95), **options: Any) -> str:
    """PNG of case (2): for each probability of the left turn, the robot's path (coloured by time),
    both predicted branches with alpha by probability, the pedestrian's true path and the discs at the
    closest approach. Returns ``out_png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, axes = plt.subplots(1, len(probabilities), figsize=(6.2 * len(probabilities), 3.9), squeeze=False)
    for ax, p_left in zip(axes[0], probabilities):
        follow = 0 if p_left >= 0.5 else 1  # the truth is the likelier branch
        case = bimodal_case(p_left, follow=follow)
        res = run_case(case, MPCController(MPCOptions.from_dict(options)), record_plans=True)
        t = res.times
        for mode, p, colour, label in zip(case.modes[0], case.probs[0], ("tab:red", "tab:orange"), ("left", "right")):
            xy = mode(t)
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=6, alpha=0.1 + 0.8 * p, solid_capstyle="round", label=f"{label} turn, p={p:.2f}")
        ax.plot(res.agents[:, 0, 0], res.agents[:, 0, 1], "k:", lw=1, label="pedestrian (truth)")
        sc = ax.scatter(res.robot[:, 0], res.robot[:, 1], c=t, cmap="viridis", s=8, zorder=3, label="robot")
        i = int(np.argmin(res.surface_distance()[:, 0]))
        ax.add_patch(Circle(res.robot[i, :2], case.scenario.robot.radius_m, color="tab:blue", alpha=0.5))
        ax.add_patch(Circle(res.agents[i, 0], AGENT_RADIUS_M, color="k", alpha=0.4))
        if res.plans[i] is not None:
            ax.plot(res.plans[i][:, 0], res.plans[i][:, 1], "b--", lw=1, label=f"MPC plan at t={t[i]:.1f} s (closest approach)")
        for j in range(0, len(t), 20):  # snapshots every 2 s
            ax.annotate(f"{t[j]:.0f}", res.robot[j, :2], xytext=(0, 6), textcoords="offset points", fontsize=6, color="tab:blue", ha="center")
            ax.plot(*res.agents[j, 0], "k.", ms=3)
            ax.annotate(f"{t[j]:.0f}", res.agents[j, 0], xytext=(4, 0), textcoords="offset points", fontsize=6)
        ax.plot(*case.scenario.goal, "g*", ms=14)
        ax.set_title(
            f"p(left)={p_left:.2f}: clearance to left {res.branch_distance(0, 0):.2f} m, right {res.branch_distance(0, 1):.2f} m\n"
            f"min to pedestrian {res.surface_distance().min():.2f} m, "
            + (f"goal reached at {t[-1]:.1f} s" if res.reached_goal() else "goal missed"),
            fontsize=9,
        )
        ax.set_aspect("equal")
        ax.set_xlim(1.5, 19.0)
        ax.set_ylim(13.5, 4.0)  # image convention: y grows downwards
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(loc="upper right", fontsize=7)
        fig.colorbar(sc, ax=ax, label="time [s]", shrink=0.7)
    fig.suptitle("MPC vs a bimodal forecast (left/right turn); branch alpha = probability", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
