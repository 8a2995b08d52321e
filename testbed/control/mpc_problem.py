"""The MPC's nonlinear program, built once per shape with CasADi ``nlpsol`` (FATROP and IPOPT).

Decision variables, in stage order (what FATROP's ``structure_detection: auto`` needs)::

    x_0 u_0 | x_1 u_1 | ... | x_{N-1} u_{N-1} | x_N u_N
    x_k = (px, py, θ, v, ω)           u_0 = (a, α)
    u_k = (a, α, s_agent, s_static)   u_N = (s_agent, s_static)      (k = 1..N-1)

Constraints, in stage order: the dynamics gap ``x_1 - F(x_0, u_0)``, the initial state
``x_0 - x_init``, then for k = 1..N-1 the gap ``x_{k+1} - F(x_k, u_k)`` followed by stage
k's path constraints, and finally stage N's path constraints. Path constraints of stage k:

* agent row j:  ``‖p_k − a_{j,k}‖ + s_agent,k / max(w_{j,k}, w_min) ≥ d_{j,k}``  — one slack per stage
  shared by the rows, scaled by each mode's relative probability ``w_{j,k}`` (a rare mode may be
  violated more for the same slack, i.e. the penalty is probability-weighted). Position, distance
  and weight are parameters per row *and stage*, so a row may hold a different agent × mode slot at
  each stage (``MPCOptions.stage_rows``);
  With ``agent_constraint='halfplane'`` the distance is replaced by ``n_{j,k} · (p_k − a_{j,k})``, ``n`` a unit
  normal per row and stage (a parameter): a linear row inside the disc's complement (the MPC faces it towards
  the warm-start plan and puts ``a`` at the far end of the agent's segment swept over the step,
  ``halfplanes.swept_halfplanes``);
* obstacle slot i:  ``‖p_k − o_i‖ + s_static,k ≥ d_static``.

Speed, turn rate, acceleration limits and ``s ≥ 0`` are variable bounds. The cost sums, per
stage, the squared distance to the carrot point, the heading misalignment with the path
``1 - cos(θ_k - ψ_k)`` (it gives a turn-on-the-spot gradient where v = 0), control effort/rate (a², α², ω²), the
probability-weighted proximity cost ``w_j · exp(-(‖p_k − a_{j,k}‖ − d_j) / ℓ)`` and the slack
penalties ``W (s + s²)``; no term couples two stages. ``F`` is one RK4 step of the unicycle
with (a, α) held over ``step_s``.

Everything that changes per step is a parameter (``p``), so the NLP is built once; solvers
are cached per shape in the process (:func:`get_problem`).

With ``ProblemShape.jit`` the primary solver's functions (cost, constraints and their derivatives) are
compiled to C by CasADi's JIT (gcc ``-O1``) instead of run by CasADi's SX virtual machine. The compiled
solver is saved, binary embedded, under ``$LOOPCAST_CACHE/mpc/`` keyed by a digest of the NLP itself and the
solver options, so a shape compiles once per machine (~35 s at 20 × 3 through 12 rows) and later processes
load it in ~0.2 s. The solutions are the same to the last bit (the same operations in the same order); the
solve takes ~0.6-0.7× the time (docs/history/solve_times.md, sessions 11-12). ``MPCOptions.jit`` turns it on by default.

:meth:`MPCProblem.solve` calls each solver through a CasADi function buffer over numpy arrays (``_SolverBuffer``),
which saves the per-call conversion of every vector (~0.5 ms per solve at 20 × 3) and changes no bit.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from forecaster.data.root import cache_root
from testbed.scenario.spec import RobotLimits

log = logging.getLogger(__name__)
NX = 5
JIT_FLAGS = ("-O1",)  # -O1: 0.71x the SX VM's solve time; -O2 0.71x at twice the compile time; -O0 0.94x
WEIGHT_NAMES = (
    "w_track", "w_terminal", "w_heading", "w_accel", "w_alpha", "w_omega", "w_proximity",
    "proximity_length_m", "w_slack", "w_static_slack", "min_slack_weight",
)  # fmt: skip


@dataclass(frozen=True)
class ProblemShape:
    """What fixes the NLP's dimensions and solver settings.

    Attributes:
        horizon_steps: N.
        step_s: MPC step.
        agent_slots: S, agent constraint rows per stage (one agent × mode slot each).
        static_slots: O, obstacle-point constraint slots.
        solvers: solver plugins to build (``fatrop``, ``ipopt``).
        max_iter: iteration limit.
        tol: convergence tolerance.
        agent_constraint: ``disc`` (``‖p − a‖ ≥ d``) or ``halfplane`` (``n · (p − a) ≥ d`` with the unit
            normal ``n`` a parameter: linear, so the agent rows are convex).
        jit: compile the primary solver's functions to C (cached on disk; see the module docstring).
        iteration_budget: 0 (off), or the primary solver's iteration limit, at which its last iterate is used
            (``SolveResult.capped``): a real-time MPC's fixed budget, with the next step's warm start going on from it.
            ``max_iter`` stays the limit at which a solve fails, so a budget above it is never reached.
    """

    horizon_steps: int
    step_s: float
    agent_slots: int
    static_slots: int
    solvers: tuple[str, ...] = ("fatrop", "ipopt")
    max_iter: int = 100
    tol: float = 1e-4
    agent_constraint: str = "disc"
    jit: bool = False
    iteration_budget: int = 0


@dataclass(frozen=True)
class SolveResult:
    """One solver call. Attributes: ok, w (decision vector), iterations, status, seconds, solver, f (the objective
    at ``w``; nan when the call failed), capped (stopped at the shape's ``iteration_budget``: ``ok`` with the last,
    unconverged iterate)."""

    ok: bool
    w: np.ndarray
    iterations: int
    status: str
    seconds: float
    solver: str
    f: float = float("nan")
    capped: bool = False


def _rk4(x: ca.SX, u: ca.SX, dt: float) -> ca.SX:
    def f(s: ca.SX) -> ca.SX:
        return ca.vertcat(s[3] * ca.cos(s[2]), s[3] * ca.sin(s[2]), s[4], u[0], u[1])

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class MPCProblem:
    """The NLP of one :class:`ProblemShape` with its solvers and index maps."""

    def __init__(self, shape: ProblemShape):
        """Long because it declares the whole CasADi problem (variables, parameters, dynamics, constraints, cost) once, in the order CasADi needs."""
        t0 = time.perf_counter()
        self.shape = shape
        n, s_n, o_n = shape.horizon_steps, shape.agent_slots, shape.static_slots
        # ---- parameters
        x_init = ca.SX.sym("x_init", NX)
        carrot = ca.SX.sym("carrot", 2, n)  # column k-1 = carrot of stage k
        heading = ca.SX.sym("heading", 2, n)  # (cos, sin) of the path direction at the carrot
        agent = ca.SX.sym("agent", 2 * n, s_n)  # column j = slot j, rows (x1, y1, x2, y2, ...)
        agent_d = ca.SX.sym("agent_d", s_n, n)  # column k-1 = stage k
        agent_w = ca.SX.sym("agent_w", s_n, n)
        agent_n = ca.SX.sym("agent_n", 2 * n, s_n)  # unit normals (halfplane rows), laid out like ``agent``
        static = ca.SX.sym("static", 2, o_n)
        static_d = ca.SX.sym("static_d")
        wts = dict(zip(WEIGHT_NAMES, ca.vertsplit(ca.SX.sym("weights", len(WEIGHT_NAMES)))))
        params = [x_init, carrot, heading, agent, agent_d, agent_w, agent_n, static, static_d, ca.vertcat(*wts.values())]
        self.param_sizes = [int(p.numel()) for p in params]
        p_all = ca.vertcat(*[ca.vec(p) for p in params])

        # ---- decision variables in stage order
        xs = [ca.SX.sym(f"x{k}", NX) for k in range(n + 1)]
        us = [ca.SX.sym("u0", 2)] + [ca.SX.sym(f"u{k}", 4) for k in range(1, n)] + [ca.SX.sym(f"u{n}", 2)]
        layout: list[ca.SX] = []
        for k in range(n + 1):
            layout += [xs[k], us[k]]
        w_all = ca.vertcat(*layout)
        offsets = np.cumsum([0] + [int(v.numel()) for v in layout])
        self.n_w = int(offsets[-1])
        self.x_idx = np.array([offsets[2 * k] + np.arange(NX) for k in range(n + 1)])  # [N+1, 5]
        self.acc_idx = np.array([offsets[2 * k + 1] + np.arange(2) for k in range(n)])  # [N, 2] (a, α) of u_0..u_{N-1}
        slack_off = [offsets[2 * k + 1] + (2 if k < n else 0) for k in range(1, n + 1)]
        self.slack_idx = np.array([[o, o + 1] for o in slack_off])  # [N, 2] slacks of stages 1..N

        # ---- constraints (stage order) and cost
        g, eq, cost = [], [], 0
        inv_w = 1.0 / ca.fmax(agent_w, wts["min_slack_weight"])  # [S, N]
        for k in range(n + 1):
            if k < n:
                g.append(xs[k + 1] - _rk4(xs[k], us[k][:2], shape.step_s))
                eq += [True] * NX
                cost += wts["w_accel"] * us[k][0] ** 2 + wts["w_alpha"] * us[k][1] ** 2
            if k == 0:
                g.append(xs[0] - x_init)
                eq += [True] * NX
                continue
            pos = xs[k][:2]
            s_agent, s_static = (us[k][2], us[k][3]) if k < n else (us[k][0], us[k][1])
            track_w = wts["w_track"] + (wts["w_terminal"] if k == n else 0)
            cost += track_w * ca.sumsqr(pos - carrot[:, k - 1]) + wts["w_omega"] * xs[k][4] ** 2
            align = ca.cos(xs[k][2]) * heading[0, k - 1] + ca.sin(xs[k][2]) * heading[1, k - 1]
            cost += wts["w_heading"] * (1 - align)
            if s_n:
                dx = pos[0] - agent[2 * (k - 1), :].T
                dy = pos[1] - agent[2 * (k - 1) + 1, :].T
                if shape.agent_constraint == "halfplane":
                    d = dx * agent_n[2 * (k - 1), :].T + dy * agent_n[2 * (k - 1) + 1, :].T
                else:
                    d = ca.sqrt(dx**2 + dy**2 + 1e-6)
                d_k, w_k = agent_d[:, k - 1], agent_w[:, k - 1]
                g.append(d + s_agent * inv_w[:, k - 1] - d_k)
                eq += [False] * s_n
                cost += wts["w_proximity"] * ca.dot(w_k, ca.exp(-(d - d_k) / wts["proximity_length_m"]))
            if o_n:
                d = ca.sqrt((pos[0] - static[0, :].T) ** 2 + (pos[1] - static[1, :].T) ** 2 + 1e-6)
                g.append(d + s_static - static_d)
                eq += [False] * o_n
            cost += wts["w_slack"] * (s_agent + s_agent**2) + wts["w_static_slack"] * (s_static + s_static**2)
        g_all = ca.vertcat(*g)
        self.lbg = np.zeros(g_all.numel())
        self.ubg = np.where(np.asarray(eq), 0.0, np.inf)
        self._least = _CallBuffer(_least_slack_function(w_all, p_all, cost, g_all, self.slack_idx.ravel()))
        nlp = {"x": w_all, "p": p_all, "f": cost, "g": g_all}
        self.solvers: dict[str, ca.Function] = {}
        self.jit_file: Path | None = None  # the compiled primary solver's cache file, when ``shape.jit``
        for i, name in enumerate(shape.solvers):
            options = _solver_options(name, shape, eq)
            if shape.jit and i == 0:
                self.solvers[name], self.jit_file = _compiled_solver(name, nlp, options)
            else:
                self.solvers[name] = ca.nlpsol(f"mpc_{name}", name, nlp, options)
        self._buffers = {name: _SolverBuffer(fn, self.lbg, self.ubg) for name, fn in self.solvers.items()}
        self.build_s = time.perf_counter() - t0

    # ---- packing helpers
    def pack_params(self, x_init, carrot, heading, agent, agent_d, agent_w, static, static_d, weights,
                    agent_n=None) -> np.ndarray:
        """Parameter vector. carrot [N, 2], heading [N, 2] unit vectors, agent [S, N, 2], agent_d and
        agent_w [S, N] per stage or [S] for every stage, static [O, 2] (solve frame); agent_n [S, N, 2]
        unit normals of the halfplane rows (unused by disc rows; None: zeros)."""
        n, s_n = self.shape.horizon_steps, self.shape.agent_slots

        def per_stage(a) -> np.ndarray:  # [S] or [S, N] -> column-major of [S, N] == row-major of [N, S]
            return np.broadcast_to(np.asarray(a, float).reshape(s_n, -1), (s_n, n)).T.ravel()

        parts = [
            np.asarray(x_init, float).ravel(),
            np.asarray(carrot, float).reshape(n, 2).ravel(),  # column-major of [2, N] == row-major of [N, 2]
            np.asarray(heading, float).reshape(n, 2).ravel(),
            np.asarray(agent, float).reshape(-1, 2 * n).ravel(),  # [2N, S] column-major == [S, 2N] row-major
            per_stage(agent_d),
            per_stage(agent_w),
            np.zeros(2 * n * s_n) if agent_n is None else np.asarray(agent_n, float).reshape(-1, 2 * n).ravel(),
            np.asarray(static, float).reshape(-1, 2).ravel(),
            np.atleast_1d(np.asarray(static_d, float)),
            np.asarray(weights, float).ravel(),
        ]
        for part, size in zip(parts, self.param_sizes):
            assert part.size == size, (part.size, size)
        return np.concatenate(parts)

    def bounds(self, limits: RobotLimits) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx): speed and turn-rate limits on x_1..x_N, acceleration limits, slacks ≥ 0."""
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        lbx[self.x_idx[1:, 3]], ubx[self.x_idx[1:, 3]] = limits.v_min_mps, limits.v_max_mps
        lbx[self.x_idx[1:, 4]], ubx[self.x_idx[1:, 4]] = -limits.omega_max_radps, limits.omega_max_radps
        lbx[self.acc_idx[:, 0]], ubx[self.acc_idx[:, 0]] = -limits.accel_max_mps2, limits.accel_max_mps2
        lbx[self.acc_idx[:, 1]], ubx[self.acc_idx[:, 1]] = -limits.alpha_max_radps2, limits.alpha_max_radps2
        lbx[self.slack_idx.ravel()] = 0.0
        return lbx, ubx

    def solve(self, solver: str, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> SolveResult:
        """One solver call; never raises for a numerical failure (``ok`` is False instead)."""
        t0 = time.perf_counter()
        w, f, ret, st = self._buffers[solver].solve(w0, p, lbx, ubx)
        finite = ret == 0 and bool(np.isfinite(w).all())
        ok = finite and bool(st.get("success", False))
        status = str(st.get("return_status", "")) if ret == 0 else "error: evaluation failed (NaN/inf in the NLP's functions)"
        iters = int(st.get("iter_count", -1)) if ret == 0 else -1
        budget = _budget(self.shape, solver)
        capped = finite and not ok and 0 < budget <= self.shape.max_iter and iters >= budget
        if ret != 0:
            w, f = np.full(self.n_w, np.nan), float("nan")
        return SolveResult(ok or capped, w, iters, status, time.perf_counter() - t0, solver, f, capped)

    def least_slacks(self, w0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``w0`` with every slack at the least value that meets its rows (the guess's own slacks ignored)."""
        w = np.array(w0, float)
        w[self.slack_idx.ravel()] = self._least(w0, p)[1]
        return w

    def merit(self, w0: np.ndarray, p: np.ndarray) -> float:
        """The objective at the guess ``w0`` with its slacks at :meth:`least_slacks`: what the warm start would score
        if only its slacks moved (the dynamics gaps left as they are). One call of an uncompiled SX function: 0.07 ms at
        the median on the bench crowd's 60 recorded NLPs at 20 × 3 (throw-away timing)."""
        return float(self._least(w0, p)[0][0])

    def stats(self, solver: str) -> dict:
        """The solver's statistics of its last :meth:`solve` (CasADi's ``nlpsol`` stats: iterations, times per
        function, ...)."""
        return self._buffers[solver].stats()


class _CallBuffer:
    """A CasADi function called through its buffer: its inputs and outputs are numpy arrays the function reads and
    writes in place. The usual keyword call converts each numpy vector to a CasADi matrix and back (~0.15 ms per
    1,000-long vector, ~0.5 ms per solve at 20 × 3); the results are the same to the last bit."""

    def __init__(self, fn: ca.Function):
        self._args = {name: np.zeros(fn.size1_in(i)) for i, name in enumerate(fn.name_in())}
        self._res = {name: np.zeros(fn.numel_out(i)) for i, name in enumerate(fn.name_out())}
        self._buffer, self._trigger = fn.buffer()
        for i, a in enumerate(self._args.values()):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res.values()):
            self._buffer.set_res(i, memoryview(r))

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Copies of the outputs for ``inputs`` in the function's input order."""
        for a, x in zip(self._args.values(), inputs):
            a[:] = x
        self._trigger()
        return [r.copy() for r in self._res.values()]


class _SolverBuffer(_CallBuffer):
    """An ``nlpsol`` solver through its buffer, its constraint bounds set once."""

    def __init__(self, fn: ca.Function, lbg: np.ndarray, ubg: np.ndarray):
        super().__init__(fn)
        self._args["lbg"][:], self._args["ubg"][:] = lbg, ubg

    def solve(self, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> tuple[np.ndarray, float, int, dict]:
        """(solution copy, objective, CasADi's return code: 0 unless an evaluation failed, stats)."""
        a = self._args
        a["x0"][:], a["p"][:], a["lbx"][:], a["ubx"][:] = w0, p, lbx, ubx
        try:
            self._trigger()
        except RuntimeError:  # an evaluation error CasADi treats as fatal
            return self._res["x"].copy(), float("nan"), -1, {}
        return self._res["x"].copy(), float(self._res["f"][0]), int(self._buffer.ret()), self.stats()

    def stats(self) -> dict:
        return dict(self._buffer.stats())


def _least_slack_function(w: ca.SX, p: ca.SX, cost: ca.SX, g: ca.SX, slack_idx: np.ndarray) -> ca.Function:
    """(w, p) -> (cost, slacks) with each slack at the least value that meets its rows: every row is linear in its
    one slack, so that value is the largest of -g/(∂g/∂s) over its rows at s = 0, floored at 0. Built from the NLP's
    own cost and constraints, so no formula is written twice."""
    slacks = w[slack_idx.tolist()]
    zero = ca.substitute(g, slacks, ca.DM.zeros(len(slack_idx)))
    jac = ca.jacobian(g, slacks)
    rows, cols = (np.asarray(a) for a in jac.sparsity().get_triplet())
    need = []
    for j in range(len(slack_idx)):
        r = rows[cols == j].tolist()
        need.append(ca.mmax(ca.fmax(-zero[r] / jac[r, j], 0)) if r else ca.SX(0))
    need = ca.vertcat(*need)
    return ca.Function("least_slacks", [w, p], [ca.substitute(cost, slacks, need), need])


def _budget(shape: ProblemShape, solver: str) -> int:
    """The iteration budget of ``solver`` in this shape: the primary solver's, 0 (none) for the fallback."""
    return shape.iteration_budget if solver == shape.solvers[0] else 0


def _solver_options(name: str, shape: ProblemShape, equality: list[bool]) -> dict:
    common: dict = {"print_time": False, "verbose_init": False}
    max_iter = min(shape.max_iter, _budget(shape, name) or shape.max_iter)
    if name == "fatrop":
        return {
            **common,
            "expand": True,
            "structure_detection": "auto",
            "equality": equality,
            "debug": False,
            "fatrop": {"print_level": 0, "max_iter": max_iter, "tol": shape.tol, "mu_init": 1e-2, "bound_push": 1e-3},
        }
    if name == "ipopt":
        return {
            **common,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": max_iter,
                "tol": shape.tol,
                "acceptable_tol": 10 * shape.tol,
                "acceptable_iter": 5,
                "mu_strategy": "adaptive",
            },
        }
    raise ValueError(f"unknown solver {name!r}; valid: ('fatrop', 'ipopt')")


def _compiled_solver(name: str, nlp: dict, options: dict) -> tuple[ca.Function, Path | None]:
    """The JIT-compiled ``nlpsol``, loaded from ``$LOOPCAST_CACHE/mpc/`` or compiled and saved there (written to a
    temporary file and renamed, so parallel workers never read half a file). Without a working C compiler the
    uncompiled solver is returned (with a logged warning) and the file is None."""
    fn = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    key = hashlib.sha1(f"{ca.__version__}|{platform.machine()}|{JIT_FLAGS}|{sorted(options.items())!r}|{fn.serialize()}".encode()).hexdigest()[:16]
    path = cache_root() / "mpc" / f"mpc_{name}_{key}.casadi"
    if path.exists():
        try:
            return ca.Function.load(str(path)), path
        except RuntimeError as err:  # a file from another platform or a broken write: compile again
            log.warning("MPC: cannot load the compiled solver %s (%s); compiling it again", path, err)
    path.parent.mkdir(parents=True, exist_ok=True)
    # CasADi writes the C source and the shared object in the working directory and removes them when the process
    # ends (a killed compile leaves tmp_casadi_* / jit_tmp*.c behind: .gitignore'd); its "directory" option moves
    # only the object files and leaves a copy of the source behind
    jit = {"jit": True, "compiler": "shell", "jit_serialize": "embed",
           "jit_options": {"flags": list(JIT_FLAGS), "verbose": False}}
    try:
        solver = ca.nlpsol(f"mpc_{name}", name, nlp, {**options, **jit})
    except RuntimeError as err:
        log.warning("MPC: JIT compilation failed (%s); using the uncompiled solver", str(err).splitlines()[-1][:200])
        return ca.nlpsol(f"mpc_{name}", name, nlp, options), None
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    solver.save(tmp)
    os.replace(tmp, path)
    return solver, path


@functools.lru_cache(maxsize=16)
def get_problem(shape: ProblemShape) -> MPCProblem:
    """The process-wide cached :class:`MPCProblem` of ``shape`` (built on first use)."""
    return MPCProblem(shape)
