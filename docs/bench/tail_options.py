"""Does any FATROP option, or a warm start that meets every row, shorten the default MPC's iteration tail? The
closed-loop NLPs of ``iteration_tail.py`` (28 crossings on non-test videos; every ``EVERY``-th solve), solved by one
build per variant; iterations only (the timing is ~0.32 ms per iteration compiled, docs/history/solve_times.md, session 12).

    OMP_NUM_THREADS=1 LOOPCAST_SDD=/path/to/sdd python docs/bench/tail_options.py [EVERY]

Prints one JSON line per variant: iterations mean / p95 / p99, failed solves, and how many first controls (a, α)
moved by more than 0.05 from the default build's (a change of solution would need the closed-loop runs again).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import testbed.control.mpc_problem as mpc_problem  # noqa: E402
from iteration_tail import record  # noqa: E402

VARIANTS = {  # name: (extra FATROP options, warm-start slacks that just meet every row: MPCProblem.least_slacks)
    "default": ({}, False),
    "mu_init 0.1": ({"mu_init": 0.1}, False),
    "mu_init 0.03": ({"mu_init": 0.03}, False),
    "mu_init 0.003": ({"mu_init": 0.003}, False),
    "mu_linear_decrease_factor 0.5": ({"mu_linear_decrease_factor": 0.5}, False),
    "barrier_tol_factor 20": ({"barrier_tol_factor": 20.0}, False),
    "no fast monotone decrease": ({"mu_allow_fast_monotone_decrease": False}, False),
    "no iterative refinement": ({"linsol_it_ref": False}, False),
    "no second-order corrections": ({"max_soc": 0}, False),
    "slacks meet the rows": ({}, True),
    "slacks meet the rows, mu_init 0.1": ({"mu_init": 0.1}, True),
}


def build(shape, extra: dict, tag: int) -> mpc_problem.MPCProblem:
    """A fresh build of ``shape`` with ``extra`` FATROP options (``max_iter`` nudged so the shape cache misses)."""
    default = mpc_problem._solver_options

    def options(name, s, eq):
        o = default(name, s, eq)
        return {**o, "fatrop": {**o["fatrop"], **extra}}

    mpc_problem._solver_options = options
    try:
        return mpc_problem.MPCProblem(replace(shape, max_iter=shape.max_iter + tag, solvers=("fatrop",), jit=False))
    finally:
        mpc_problem._solver_options = default


def main(every: int = 3) -> None:
    shape, nlps = record(2)
    nlps = nlps[::every]
    reference = None
    for tag, (name, (extra, slacks)) in enumerate(VARIANTS.items()):
        problem = build(shape, extra, tag)
        iters, failed, first = [], 0, []
        for w0, p, lbx, ubx in nlps:
            res = problem.solve("fatrop", problem.least_slacks(w0, p) if slacks else w0, p, lbx, ubx)
            iters.append(res.iterations if res.ok else problem.shape.max_iter)
            failed += not res.ok
            first.append(res.w[problem.acc_idx[0]])
        first = np.asarray(first)
        reference = first if reference is None else reference
        moved = np.nanmax(np.abs(first - reference), axis=1)
        it = np.asarray(iters)
        print(json.dumps({"variant": name, "solves": len(it), "iterations_mean": round(float(it.mean()), 2),
                          "iterations_p95": float(np.percentile(it, 95)), "iterations_p99": round(float(np.percentile(it, 99)), 1),
                          "failed": failed, "first_control_moved_gt_0.05": int(np.sum(moved > 0.05))}), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
