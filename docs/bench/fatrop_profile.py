"""Where one FATROP solve of the default MPC (20 agents × 3 modes through 12 disc rows per stage) spends its time,
uncompiled and JIT-compiled: CasADi's per-function evaluation times (``nlpsol.stats()``) against the whole solve,
on the very same NLPs (the bench crowd's closed-loop solves, recorded, then solved again by each).

    OMP_NUM_THREADS=1 python docs/bench/fatrop_profile.py [SEEDS]

Prints one JSON line per solver build: mean / p95 solve ms, mean / p95 iterations, mean ms per function
(f, g, grad_f, jac_g, hess_l) and the share of the solve they take; the rest is FATROP's own work (its
factorisations, line search, bookkeeping) and the interface around it.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np

from testbed.bench.mpc import recorded_nlps
from testbed.control.mpc_problem import get_problem

FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def main(seeds: int = 2) -> None:
    shape, record = recorded_nlps(20, 3, {}, seeds)
    for jit in (False, True):
        problem = get_problem(replace(shape, jit=jit))
        solve_ms, iters, per_fn = [], [], {f: [] for f in FUNCTIONS}
        for w0, p, lbx, ubx in record:
            res = problem.solve("fatrop", w0, p, lbx, ubx)
            st = problem.stats("fatrop")
            solve_ms.append(1e3 * res.seconds)
            iters.append(res.iterations)
            for f in FUNCTIONS:
                per_fn[f].append(1e3 * st.get(f"t_proc_{f}", 0.0))
        evals = np.sum([per_fn[f] for f in FUNCTIONS], axis=0)
        print(json.dumps({
            "jit": jit, "solves": len(record), "solve_ms_mean": round(float(np.mean(solve_ms)), 2),
            "solve_ms_p95": round(float(np.percentile(solve_ms, 95)), 2), "iterations_mean": round(float(np.mean(iters)), 2),
            "iterations_p95": round(float(np.percentile(iters, 95)), 1),
            "ms_per_solve": {f: round(float(np.mean(v)), 3) for f, v in per_fn.items()},
            "evaluation_share": round(float(np.sum(evals) / np.sum(solve_ms)), 3),
            "ms_per_iteration": round(float(np.sum(solve_ms) / np.sum(iters)), 3),
        }))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
