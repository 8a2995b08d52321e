"""FATROP iterations per solve over 5 crowd seeds (docs/history/solve_times.md, session 8): the 10 x 3 default, 20 x 3
through 12 rows per stage, and that with a larger slack floor or a 10x / 3.3x lower slack weight. Iteration
counts do not depend on the machine's load; the p95 column does (read it only on a quiet machine).

    python docs/bench/iteration_seeds.py      # one JSON line per variant
"""

import json

import numpy as np

from testbed.bench.mpc import _bench_solver

VARIANTS = [("10x3 session-8 default", 10, {"stage_rows": 0}), ("20x3 r12", 20, {"stage_rows": 12}),
            ("20x3 r12 min_slack_weight 0.1", 20, {"stage_rows": 12, "min_slack_weight": 0.1}),
            ("20x3 r12 w_slack 100", 20, {"stage_rows": 12, "w_slack": 100.0}),
            ("20x3 r12 w_slack 300", 20, {"stage_rows": 12, "w_slack": 300.0}),
            ("10x3 w_slack 100", 10, {"stage_rows": 0, "w_slack": 100.0})]

for name, agents, options in VARIANTS:
    rows = [_bench_solver(agents, 3, "fatrop", 30, seed, options) for seed in range(5)]
    print(json.dumps({"variant": name, "iterations_by_seed": [round(r["mean_iter"], 1) for r in rows],
                      "mean_iterations": round(float(np.mean([r["mean_iter"] for r in rows])), 2),
                      "p95_ms_by_seed": [round(r["p95_ms"], 1) for r in rows]}), flush=True)
