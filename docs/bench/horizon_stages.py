"""Throw-away (session 16): the solve time of 12 x 0.4 s stages against the default 16 x 0.3 s over the same 4.8 s,
in the bench's crowd (20 agents x 3 modes), the two shapes interleaved seed by seed.

    OMP_NUM_THREADS=1 python docs/bench/horizon_stages.py jit     # compiled, as the default MPC

Output: one JSON line (docs/bench/horizon_stages_session16.json; README, "Solve times", "Tried").
"""

import json
import sys

import numpy as np

from testbed.bench.mpc import solver_run

SHAPES = {"16x0.3": {}, "12x0.4": {"horizon_steps": 12, "step_s": 0.4}}


def main(jit: bool, seeds: int = 4, steps: int = 30) -> dict:
    times: dict[str, list[float]] = {k: [] for k in SHAPES}
    iters: dict[str, list[int]] = {k: [] for k in SHAPES}
    for seed in range(seeds):
        for name, extra in SHAPES.items():
            stats, _ = solver_run(20, 3, "fatrop", steps, seed, {"stage_rows": 12, "jit": jit, **extra})
            times[name] += list(stats["solve_times_ms"])
            iters[name] += list(stats["iterations"])
    return {"jit": jit, **{k: {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)), "n": len(v),
                               "iter_mean": float(np.mean(iters[k])), "iter_p95": float(np.percentile(iters[k], 95))}
                           for k, v in times.items()}}


if __name__ == "__main__":
    print(json.dumps(main(len(sys.argv) > 1 and sys.argv[1] == "jit")))
