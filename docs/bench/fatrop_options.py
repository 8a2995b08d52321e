"""FATROP settings tried on the 20 × 3 bench crowd in session 7 (docs/history/solve_times.md): a row per slot,
30 rows per stage, tol 1e-3, the acceptable-point stop and mu_init 0.1; one JSON line per setting.
Iteration counts do not depend on machine load; the times do (compare within one run).

    python docs/bench/fatrop_options.py
"""

from __future__ import annotations

import json

import testbed.control.mpc_problem as mpc_problem
from testbed.bench.mpc import _bench_solver

# (label, agents, modes, MPCOptions overrides, extra FATROP options)
SETTINGS = [
    ("10x3", 10, 3, {"stage_rows": 0}, {}),
    ("20x3", 20, 3, {"stage_rows": 0}, {}),
    ("20x3 rows30", 20, 3, {"stage_rows": 30}, {}),
    ("20x3 tol1e-3", 20, 3, {"stage_rows": 0, "tol": 1e-3}, {}),
    ("20x3 rows30 tol1e-3", 20, 3, {"stage_rows": 30, "tol": 1e-3}, {}),
    ("20x3 acc1e-3/2", 20, 3, {"stage_rows": 0}, {"tol_acceptable": 1e-3, "acceptable_iter": 2}),
    ("20x3 rows30 acc1e-3/2", 20, 3, {"stage_rows": 30}, {"tol_acceptable": 1e-3, "acceptable_iter": 2}),
    ("20x3 mu1e-1", 20, 3, {"stage_rows": 0}, {"mu_init": 1e-1}),
]


def main() -> None:
    default_options = mpc_problem._solver_options
    for label, agents, modes, options, fatrop in SETTINGS:
        def with_fatrop(name, shape, equality, fatrop=fatrop):
            opts = default_options(name, shape, equality)
            if name == "fatrop":
                opts["fatrop"].update(fatrop)
            return opts

        mpc_problem._solver_options = with_fatrop
        mpc_problem.get_problem.cache_clear()  # rebuild the NLP with these solver options
        row = _bench_solver(agents, modes, "fatrop", 30, 0, options)
        print(json.dumps({"setting": label, **{k: round(v, 2) for k, v in row.items() if isinstance(v, float)}}), flush=True)
    mpc_problem._solver_options = default_options


if __name__ == "__main__":
    main()
