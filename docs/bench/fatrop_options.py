"""FATROP settings tried on the 20 × 3 bench crowd in session 7 (README, "Solve times"): a row per slot,
30 rows per stage, tol 1e-3, the acceptable-point stop and mu_init 0.1; one JSON line per setting.
Iteration counts do not depend on machine load; the times do (compare within one run).

    python docs/bench/fatrop_options.py
"""
import json, sys, numpy as np
from testbed.bench.mpc import _bench_solver
import testbed.control.mpc_problem as mp
orig = mp._solver_options
def patched(extra):
    def f(name, shape, eq):
        o = orig(name, shape, eq)
        if name == "fatrop": o["fatrop"].update(extra)
        return o
    return f
cfgs = [("10x3", 10, 3, {}, {}), ("20x3", 20, 3, {}, {}), ("20x3 rows30", 20, 3, {"stage_rows": 30}, {}),
        ("20x3 tol1e-3", 20, 3, {"tol": 1e-3}, {}),
        ("20x3 rows30 tol1e-3", 20, 3, {"stage_rows": 30, "tol": 1e-3}, {}),
        ("20x3 acc1e-3/2", 20, 3, {"tol": 1.0001e-4}, {"tol_acceptable": 1e-3, "acceptable_iter": 2}),
        ("20x3 rows30 acc1e-3/2", 20, 3, {"stage_rows": 30, "tol": 1.0002e-4}, {"tol_acceptable": 1e-3, "acceptable_iter": 2}),
        ("20x3 mu1e-1", 20, 3, {"tol": 1.0003e-4}, {"mu_init": 1e-1}),
        ]
for name, a, m, opts, extra in cfgs:
    mp._solver_options = patched(extra)
    mp.get_problem.cache_clear()
    r = _bench_solver(a, m, "fatrop", 30, 0, opts)
    print(json.dumps({"cfg": name, **{k: round(v, 2) for k, v in r.items() if isinstance(v, float)}}), flush=True)
