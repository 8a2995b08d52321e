"""Is it the slots or the crowd? FATROP iterations and solve times of MPCs of different sizes in the same crowd
(docs/history/solve_times.md, session 10). Pooled over the bench's 5 crowd seeds × 30 closed-loop solves each.

    python docs/bench/crowd_vs_slots.py                      # the session-10 rows, one JSON line each
    python docs/bench/crowd_vs_slots.py '[[20, 10, {"stage_rows": 0}]]'   # [crowd walkers, MPC agents, MPCOptions overrides]

Rows per stage default to the MPC default (12 since session 10); `{"stage_rows": 0}` is a row per slot.
Iteration counts do not depend on the machine's load; the millisecond columns do.
"""

import json
import sys

import numpy as np

from testbed.bench.mpc import solver_run

ROWS = [[10, 10, {"stage_rows": 0}], [20, 10, {"stage_rows": 0}], [20, 20, {"stage_rows": 12}], [20, 20, {"stage_rows": 30}],
        [20, 20, {"stage_rows": 0}],
        [20, 20, {"stage_rows": 12, "w_proximity": 0.0}], [20, 20, {"stage_rows": 12, "w_heading": 0.0}],
        [20, 20, {"stage_rows": 12, "w_slack": 100.0}]]


def pooled(crowd: int, agents: int, options: dict, seeds: int = 5, solves: int = 30) -> dict:
    """Iterations and times of every solve of ``seeds`` crowds, pooled."""
    its, ms = [], []
    for seed in range(seeds):
        stats, _ = solver_run(agents, 3, "fatrop", solves, seed, options, crowd=crowd)
        its += stats["iterations"]
        ms += stats["solve_times_ms"]
    return {"crowd": crowd, "agents": agents, **options, "mean_iter": round(float(np.mean(its)), 2),
            "p95_iter": float(np.percentile(its, 95)),
            "p50_ms": round(float(np.percentile(ms, 50)), 1), "p95_ms": round(float(np.percentile(ms, 95)), 1)}


if __name__ == "__main__":
    for crowd, agents, options in (json.loads(sys.argv[1]) if len(sys.argv) > 1 else ROWS):
        print(json.dumps(pooled(crowd, agents, options)), flush=True)
