"""What calling FATROP through CasADi's function buffer saves (``MPCProblem.solve``, session 12) against the plain
keyword call, which converts every numpy vector to a CasADi matrix and back: the bench crowd's recorded closed-loop
NLPs of the default shape (20 agents × 3 modes through 12 rows per stage, uncompiled), each solved ``REPEATS`` times
both ways, interleaved; the median of each kept.

    OMP_NUM_THREADS=1 python docs/bench/buffer_call.py [REPEATS]

Prints one JSON line: p50 / p95 ms both ways, the median per-solve saving in ms, and whether every solution was
identical.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from testbed.bench.mpc import recorded_nlps
from testbed.control.mpc_problem import get_problem


def main(repeats: int = 5) -> None:
    shape, record = recorded_nlps(20, 3, {}, seeds=2)
    problem = get_problem(shape)
    fn = problem.solvers["fatrop"]
    keyword_ms, buffer_ms, same = [], [], True
    for w0, p, lbx, ubx in record:
        k_t, b_t = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=problem.lbg, ubg=problem.ubg)
            w_keyword = np.asarray(out["x"], dtype=float).ravel()
            k_t.append(1e3 * (time.perf_counter() - t0))
            res = problem.solve("fatrop", w0, p, lbx, ubx)
            b_t.append(1e3 * res.seconds)
        keyword_ms.append(float(np.median(k_t)))
        buffer_ms.append(float(np.median(b_t)))
        same &= bool(np.array_equal(w_keyword, res.w))
    k, b = np.asarray(keyword_ms), np.asarray(buffer_ms)
    print(json.dumps({"solves": len(record), "keyword_p50_ms": round(float(np.median(k)), 3),
                      "keyword_p95_ms": round(float(np.percentile(k, 95)), 3), "buffer_p50_ms": round(float(np.median(b)), 3),
                      "buffer_p95_ms": round(float(np.percentile(b, 95)), 3),
                      "saving_median_ms": round(float(np.median(k - b)), 3), "identical": same}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
