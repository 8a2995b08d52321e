"""FATROP solve times and iterations pooled over the MPC bench's 5 crowd seeds x 30 closed-loop solves
(docs/controllers/halfplane.md, session 9): the 10 x 3 disc default beside 20 x 3 / 20 x 5 with half-plane rows.
Iteration counts do not depend on the machine's load; the p50 / p95 columns do (read them only on a quiet machine,
and only as ratios within one run).

    python docs/bench/halfplane_seeds.py [REPEATS]     # one JSON line per variant and repeat
"""

import json
import sys

import numpy as np

from testbed.bench.mpc import solver_run

VARIANTS = [("10x3 disc (session-9 default)", 10, 3, {"stage_rows": 0}),
            ("20x3 disc, a row per slot", 20, 3, {"stage_rows": 0}),
            ("20x3 halfplane, 12 rows", 20, 3, {"agent_constraint": "halfplane", "stage_rows": 12}),
            ("20x3 halfplane, 20 rows", 20, 3, {"agent_constraint": "halfplane", "stage_rows": 20}),
            ("20x3 halfplane, 30 rows", 20, 3, {"agent_constraint": "halfplane", "stage_rows": 30}),
            ("20x5 halfplane, 12 rows", 20, 5, {"agent_constraint": "halfplane", "stage_rows": 12})]


def solves(agents: int, modes: int, options: dict, seed: int) -> tuple[list[float], list[int]]:
    stats, _ = solver_run(agents, modes, "fatrop", 30, seed, options)
    return stats["solve_times_ms"], stats["iterations"]


for repeat in range(int(sys.argv[1]) if len(sys.argv) > 1 else 1):
    for name, agents, modes, options in VARIANTS:
        times, iters = [], []
        for seed in range(5):
            t, i = solves(agents, modes, options, seed)
            times, iters = times + t, iters + i
        print(json.dumps({"variant": name, "repeat": repeat, "mean_iterations": round(float(np.mean(iters)), 2),
                          "p50_ms": round(float(np.percentile(times, 50)), 1), "p95_ms": round(float(np.percentile(times, 95)), 1),
                          "max_ms": round(max(times), 1)}), flush=True)
