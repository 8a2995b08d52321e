"""``MPCOptions``: every knob of the MPC, its default and its valid range."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from typing import Any

from testbed.control.safety import SafetyFilter
from testbed.options import check_ranges, from_options

SOLVERS = ("fatrop", "ipopt")
AGENT_CONSTRAINTS = ("disc", "halfplane")
MODE_SELECTIONS = ("probable", "cover")


JIT_ENV = "LOOPCAST_MPC_JIT"


def jit_default() -> bool:
    """``MPCOptions.jit``'s default: on, unless the environment says ``LOOPCAST_MPC_JIT=0`` (the test suite does: its
    many small shapes would each compile once on a fresh machine, for solutions that are the same bit for bit)."""
    value = os.environ.get(JIT_ENV, "1").strip().lower()
    if value not in ("0", "1", "false", "true", "no", "yes", "off", "on"):
        raise ValueError(f"environment variable {JIT_ENV}={os.environ[JIT_ENV]!r}: expected 1 or 0 (true/false, yes/no, on/off)")
    return value in ("1", "true", "yes", "on")


def _range(lo: float, hi: float, lo_open: bool = False) -> tuple[float, float, bool]:
    return (lo, hi, lo_open)


# field -> (lo, hi, lo_open); hi may be inf. Checked in MPCOptions.__post_init__.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "horizon_steps": _range(5, 60),
    "step_s": _range(0.05, 1.0),
    "max_agents": _range(0, 64),
    "max_modes": _range(1, 20),
    "stage_rows": _range(0, 1280),
    "static_slots": _range(0, 64),
    "consider_radius_m": _range(0.0, math.inf, True),
    "min_mode_probability": _range(0.0, 1.0),
    "safety_margin_m": _range(0.0, 2.0),
    "static_margin_m": _range(0.0, 1.0),
    "ref_speed_mps": _range(0.0, 5.0, True),
    "max_iter": _range(1, 1000),
    "iteration_budget": _range(0, 1000),
    "tol": _range(1e-10, 1.0),
    "time_budget_s": _range(0.0, math.inf, True),
    "infeasible_slack_m": _range(0.0, math.inf, True),
    "grid_cell_m": _range(0.02, 2.0),
    "preferred_clearance_m": _range(0.0, 10.0),
    "obstacle_spacing_m": _range(0.02, 2.0),
    "reroute_distance_m": _range(0.0, math.inf, True),
    "stuck_s": _range(0.1, math.inf, True),
    "w_track": _range(0.0, math.inf),
    "w_terminal": _range(0.0, math.inf),
    "w_heading": _range(0.0, math.inf),
    "w_accel": _range(0.0, math.inf),
    "w_alpha": _range(0.0, math.inf),
    "w_omega": _range(0.0, math.inf),
    "w_proximity": _range(0.0, math.inf),
    "proximity_length_m": _range(0.0, 10.0, True),
    "w_slack": _range(0.0, math.inf, True),
    "w_static_slack": _range(0.0, math.inf, True),
    "min_slack_weight": _range(0.0, 1.0, True),
    "safety_probability_floor": _range(0.0, 1.0),
    "safety_horizon_s": _range(0.1, 10.0),
    "safety_unknown_speed_mps": _range(0.0, 20.0),
    "safety_max_jitter_m": _range(0.0, 5.0),
    "safety_jitter_deadband_m": _range(0.0, 5.0),
    "safety_unknown_for_s": _range(0.0, 10.0),
    "safety_towards_margin_deg": _range(0.0, 90.0),
}


@dataclass(frozen=True)
class MPCOptions:
    """Options of :class:`testbed.control.mpc.MPCController` (``load_controller('mpc', **options)``).

    Structural options (``horizon_steps``, ``step_s``, ``max_agents``, ``max_modes``,
    ``stage_rows``, ``agent_constraint``, ``static_slots``, ``solver``, ``fallback_solver``, ``max_iter``, ``tol``,
    ``jit``) fix the
    NLP, which is built once and cached per process; everything else only changes its
    parameters.

    Attributes:
        horizon_steps: N, number of MPC steps (16 × 0.3 s = 4.8 s, the forecast horizon).
        step_s: MPC step (the forecast's 0.4 s grid is interpolated onto it).
        max_agents: agents with constraint slots (nearest first); slots = max_agents × max_modes. 20 since
            session 10 (10 before), through ``stage_rows`` = 12 rows per stage.
        max_modes: modes per agent given a slot (chosen by ``mode_selection``).
        mode_selection: which of an agent's modes get its slots: ``probable`` (default: the most likely first)
            or ``cover`` (``slots.covering_modes``: the most likely, then those farthest from the chosen ones
            weighted by probability; each chosen mode weighted by the probability of the modes nearest it).
        stage_rows: agent constraint rows per NLP stage. 0: one row per slot, every slot at every stage
            (the default before session 10). n > 0 (default 12): n rows, filled at each stage with the n slots
            nearest the warm-start plan there (``slots.nearest_per_stage``), so the solver's size follows n,
            not the slots. 20 × 3 through 12 rows is faster than the old 10 × 3 with a row per slot in every
            bench crowd and matched it in the loop (docs/history/solve_times.md, session 10).
        agent_constraint: ``disc`` (default: ``‖p − a‖ ≥ d``, non-convex) or ``halfplane``: each row is a
            half-plane ``n · (p − a) ≥ d`` that clears the agent's segment swept over the step, facing the
            warm-start plan (``halfplanes.swept_halfplanes``): linear, inside the disc's complement, re-linearised every
            step as in sequential convex MPC. Fewer, cheaper FATROP iterations (20 × 3 through 12 rows: p95
            0.51× the session-9 10 × 3 disc default's), but on the non-test videos it raised p2t's at-fault contacts
            (docs/controllers/halfplane.md), so it is not the default.
        static_slots: obstacle-boundary points (nearest to the previous plan) constrained per step.
        consider_radius_m: agents farther than this from the robot get no slot.
        min_mode_probability: modes below this probability get no slot (an agent's most likely mode always does).
        safety_margin_m: required surface clearance to agents (robot and agent radii added).
        static_margin_m: required clearance to obstacles beyond the robot radius; also inflates the grid.
        ref_speed_mps: speed of the carrot along the reference path (clipped to the robot's v_max).
        solver: primary NLP solver, ``fatrop`` (default, fastest here) or ``ipopt``.
        fallback_solver: tried when the primary one fails: ``ipopt``, ``fatrop`` or ``none``.
        max_iter: iteration limit of each solver; a solve that reaches it failed (the fallback solver is tried).
        iteration_budget: the primary solver's iteration limit in a real-time MPC (15, the default since session
            21), or 0: solve to convergence (``max_iter``), as until session 20. A solve that reaches the budget is
            used as it stands (its last iterate, counted in ``stats['capped']``), its first step checked by the
            safety filter like any other, and the next step warm-starts from it. This bounds the solve time by the
            iteration count rather than the wall clock, so a sweep still reproduces. FATROP reports one iteration
            more than its limit (``iterations``: a budget of 15 shows as 16). Alone it cost arrivals, as capped plans
            cut into discs and the brake acted more (session 20); with ``finish_capped_cuts`` the brake acts about
            as often as converged (+3-9 % on the dev videos, docs/controllers/session21/).
        finish_capped_cuts: with an ``iteration_budget``, a capped plan whose first step cuts deeper into a likely
            mode's disc (where the brake would act, ``infeasible_slack_m``) is solved on from its iterate, to
            convergence within ``max_iter``, before the brake is considered (``stats['finished']``). Session 20 found
            the budget's lost arrivals there: a solve stopped with the plan still inside a newly forecast mode's disc.
            Few steps take this path, so the budget's bound on the p95 holds (``testbed bench --mpc``,
            docs/controllers/session21/loop_times.py).
        finish_capped_overrides: with an ``iteration_budget``, a capped plan whose command the passive-safety filter
            would override is solved on the same way (``stats['finished_overrides']``). Off by default: session 21
            traced a lost p2t arrival to capped plans the filter then overrode (it rolls out the whole braking
            manoeuvre; the first-step test does not see a cut-in later on), but on the non-test videos it changed 4
            of 550 outcomes, 2 each way, and the fallback steps by -1 to -4 % (session 22,
            docs/controllers/session22/); in the wedged case under a budget of 2 it is what lets the robot arrive.
        tol: solver convergence tolerance.
        jit: compile the primary solver's NLP functions to C (gcc via CasADi's JIT), cached on disk per shape
            under ``$LOOPCAST_CACHE/mpc/``: the same solutions bit for bit in ~0.6-0.7× the solve time, after a
            one-off compile of ~25-35 s per shape and machine (``mpc_problem``). On by default (the default 20 × 3's
            p95 solve 11-12 ms against 17-19 ms uncompiled on a slow day, docs/history/solve_times.md); ``LOOPCAST_MPC_JIT=0`` turns the default off (:func:`jit_default`), and
            without a C compiler the MPC warns and runs uncompiled.
        time_budget_s: wall-clock budget of one step's solves; a solve over it counts as late and the
            brake fallback acts (the solution still warm-starts the next step). Default ``inf`` (off):
            a wall-clock rule makes episodes depend on machine load, so a sweep would not reproduce;
            ``max_iter`` bounds the solve instead. Set e.g. 0.1 to emulate a 10 Hz real-time robot.
        infeasible_slack_m: a solution whose agent-constraint violation in the first MPC step exceeds this
            (the robot cannot keep its discs apart) is treated as infeasible: the brake fallback acts.
        grid_cell_m: cell of the coarse grid for the global path.
        preferred_clearance_m: the grid path pays extra within this distance of walls.
        obstacle_spacing_m: spacing of the obstacle-boundary points.
        reroute_distance_m: re-extract the global path from the robot when it is this far from it.
        stuck_s: after standing still this long away from the goal, plan the global path again around the
            standing agents (freezing-robot recovery, ``PathTracking._detour_if_stuck``; inf: never).
        brake_start: a second warm start where the first does badly. After the solve from the shifted previous plan,
            if it failed or its objective is above what a braking guess (brake at the limit, then stand) scores as
            it stands (``MPCProblem.merit``: the objective with the slacks just meeting the rows), the braking guess
            is solved too and the lower objective is kept. The shifted plan holds the solver in its homotopy class:
            beside an agent walking the robot's way it races the agent rather than letting it pass, and is carried
            metres off its route (docs/history/issue13.md, "Session 13"). Session 13 picked one guess by merit before a single
            solve; it cost the oracle's success on both video sets, which this version does not (docs/history/issue13.md,
            "Session 14").
        w_track: weight of the squared distance to the carrot, per step.
        w_terminal: extra weight of the squared distance to the last carrot.
        w_heading: weight of the heading misalignment 1 - cos(θ - path direction at the carrot), per step.
        w_accel: weight of acceleration² (control effort / rate of v).
        w_alpha: weight of angular acceleration² (rate of ω).
        w_omega: weight of ω² (turning effort).
        w_proximity: weight of the probability-weighted proximity cost exp(-(d - d_min)/proximity_length_m).
        proximity_length_m: decay length of the proximity cost.
        w_slack: penalty on the (probability-weighted) agent-constraint slack, linear + quadratic.
        w_static_slack: penalty on the obstacle-constraint slack, linear + quadratic.
        min_slack_weight: floor of a mode's relative probability in the slack scaling (a mode with
            relative probability w may be violated by slack / max(w, min_slack_weight)).
        safety_filter: check every command with the passive-safety filter (testbed.control.safety):
            after it the robot must still be able to brake clear of every mode with probability >=
            ``safety_probability_floor`` (default 0: every mode) over ``safety_horizon_s``, else an
            evasive manoeuvre is sent.
        safety_unknown_speed_mps: the speed the filter assumes, in any direction, for an agent whose velocity is not
            yet known (``safety_unknown_for_s`` after it appears); 0 treats it as standing still.
        safety_max_jitter_m: cap of the filter's margin for an agent's observed jitter (0: no jitter margin).
        safety_jitter_deadband_m: only the jitter above this counts (0.3 m: SDD's usual box wobble; 0: all of it).
        safety_unknown_for_s: how long after it appears an agent without a forecast counts as moving at
            ``safety_unknown_speed_mps`` in any direction: 0.4 s (default since session 11), the forecast period, so
            until a forecast can hold it; 0.1 s: its first step only (before).
        safety_towards_margin_deg: the filter counts the robot as moving towards an agent inside its reach while its
            velocity is within 90° + this of the agent's direction (the world's at-fault rule is 90°: any positive
            component). 10° since session 18, against the 90° knife-edge of an inexact forecast; 0: the world's rule.
    """

    horizon_steps: int = 16
    step_s: float = 0.3
    max_agents: int = 20
    max_modes: int = 3
    mode_selection: str = "probable"
    stage_rows: int = 12
    agent_constraint: str = "disc"
    static_slots: int = 12
    consider_radius_m: float = 8.0
    min_mode_probability: float = 0.02
    safety_margin_m: float = 0.2
    static_margin_m: float = 0.1
    ref_speed_mps: float = 1.0
    solver: str = "fatrop"
    fallback_solver: str = "ipopt"
    max_iter: int = 100
    iteration_budget: int = 15
    finish_capped_cuts: bool = True
    finish_capped_overrides: bool = False
    tol: float = 1e-4
    jit: bool = field(default_factory=jit_default)
    time_budget_s: float = math.inf
    infeasible_slack_m: float = 0.15
    grid_cell_m: float = 0.2
    preferred_clearance_m: float = 1.0
    obstacle_spacing_m: float = 0.2
    reroute_distance_m: float = 2.0
    stuck_s: float = 2.0
    brake_start: bool = True
    w_track: float = 1.0
    w_terminal: float = 5.0
    w_heading: float = 0.2
    w_accel: float = 0.2
    w_alpha: float = 0.05
    w_omega: float = 0.1
    w_proximity: float = 1.0
    proximity_length_m: float = 0.3
    w_slack: float = 1000.0
    w_static_slack: float = 1000.0
    min_slack_weight: float = 0.02
    safety_filter: bool = SafetyFilter.enabled
    safety_probability_floor: float = SafetyFilter.probability_floor
    safety_horizon_s: float = SafetyFilter.horizon_s
    safety_unknown_speed_mps: float = SafetyFilter.unknown_speed_mps
    safety_max_jitter_m: float = SafetyFilter.max_jitter_margin_m
    safety_jitter_deadband_m: float = SafetyFilter.jitter_deadband_m
    safety_unknown_for_s: float = SafetyFilter.unknown_for_s
    safety_towards_margin_deg: float = SafetyFilter.towards_margin_deg

    def __post_init__(self) -> None:
        for name in ("horizon_steps", "max_agents", "max_modes", "stage_rows", "static_slots", "max_iter",
                     "iteration_budget"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"MPCOptions.{name} must be an int, got {value!r}")
        # a string such as "false" would otherwise count as True
        for name in ("jit", "safety_filter", "brake_start", "finish_capped_cuts",
                     "finish_capped_overrides"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"MPCOptions.{name} must be True or False, got {getattr(self, name)!r}")
        check_ranges(self, _RANGES)
        if self.solver not in SOLVERS:
            raise ValueError(f"MPCOptions.solver = {self.solver!r} is out of range; valid: {SOLVERS}")
        if self.agent_constraint not in AGENT_CONSTRAINTS:
            raise ValueError(f"MPCOptions.agent_constraint = {self.agent_constraint!r} is out of range; valid: {AGENT_CONSTRAINTS}")
        if self.mode_selection not in MODE_SELECTIONS:
            raise ValueError(f"MPCOptions.mode_selection = {self.mode_selection!r} is out of range; valid: {MODE_SELECTIONS}")
        if self.fallback_solver not in SOLVERS + ("none",):
            raise ValueError(f"MPCOptions.fallback_solver = {self.fallback_solver!r} is out of range; valid: {SOLVERS + ('none',)}")

    @property
    def agent_slots(self) -> int:
        return self.max_agents * self.max_modes

    @property
    def agent_rows(self) -> int:
        """Agent constraint rows per NLP stage: every slot, or ``stage_rows`` of them when fewer."""
        return min(self.stage_rows, self.agent_slots) if self.stage_rows else self.agent_slots

    @classmethod
    def from_dict(cls, options: dict[str, Any]) -> "MPCOptions":
        """Build from keyword options; an unknown key is a ValueError listing the valid ones."""
        return from_options(cls, options, "MPC")
