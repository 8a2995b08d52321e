"""Does FATROP use a dual warm start? (docs/history/solve_times.md, session 10.) Each solve is given the previous
solve's multipliers (``lam_g0``, ``lam_x0``) beside the shifted primal guess, and the FATROP iterations are
compared with the primal-only warm start on the bench's 5 crowd seeds × 30 solves.

    python docs/bench/fatrop_dual_warm_start.py      # one JSON line per variant and warm start
"""

import json
import time

import numpy as np

from testbed.bench.mpc import solver_run
from testbed.control import mpc_problem


class _WithDuals:
    """``MPCProblem.solve`` by the keyword call, passing the previous call's multipliers as the initial ones (the
    problem's own ``solve`` goes through a function buffer that takes the primal guess only)."""

    def __init__(self, problem):
        self.problem, self.duals = problem, {}

    def __call__(self, solver, w0, p, lbx, ubx):
        fn, t0 = self.problem.solvers[solver], time.perf_counter()
        out = fn(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=self.problem.lbg, ubg=self.problem.ubg, **self.duals)
        self.duals = {"lam_g0": out["lam_g"], "lam_x0": out["lam_x"]}
        st, w = fn.stats(), np.asarray(out["x"], dtype=float).ravel()
        return mpc_problem.SolveResult(bool(st["success"]), w, int(st["iter_count"]), str(st["return_status"]),
                                       time.perf_counter() - t0, solver)


def iterations(agents: int, options: dict, duals: bool) -> list[int]:
    its = []
    for seed in range(5):
        mpc_problem.get_problem.cache_clear()
        if duals:
            original = mpc_problem.MPCProblem.__init__

            def init(self, shape, _original=original):
                _original(self, shape)
                self.solve = _WithDuals(self)

            mpc_problem.MPCProblem.__init__ = init
        try:
            stats, _ = solver_run(agents, 3, "fatrop", 30, seed, options)
        finally:
            if duals:
                mpc_problem.MPCProblem.__init__ = original
        its += stats["iterations"]
    return its


for name, agents, options in [("10x3, a row per slot (the default until session 10)", 10, {"stage_rows": 0}), ("20x3 r12", 20, {"stage_rows": 12})]:
    base, warm = iterations(agents, options, False), iterations(agents, options, True)
    print(json.dumps({"variant": name, "mean_iter_primal": round(float(np.mean(base)), 2),
                      "mean_iter_primal_dual": round(float(np.mean(warm)), 2), "identical_per_solve": base == warm}))
