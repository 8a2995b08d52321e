"""Where the default MPC's FATROP solve spends its time, by FATROP's own phase timers and, with ``--perf``, by the
native library the CPU is in (Linux ``perf``): function evaluations against linear algebra against the rest.

    OMP_NUM_THREADS=1 python docs/bench/fatrop_phases.py [--perf] [REPEATS]

The NLPs are the bench crowd's recorded closed-loop solves (``testbed bench --mpc``'s 20 × 3 through 12 rows, seeds
0-1, 60 solves), each solved ``REPEATS`` times (default 5) by the uncompiled and the compiled (``jit``) build.

Prints one JSON line per build: ms per solve in each phase (FATROP's ``stats()['fatrop']``: ``compute_sd`` is the
search direction, i.e. the Riccati factorisation and solve with its iterative refinement; ``eval_*`` are the
function and derivative evaluations including CasADi's copies into FATROP's blocks; ``other`` is the rest of
FATROP's time, its line search and iterate bookkeeping; ``outside`` is the Python call around it), for all solves
and for the long (≥ 20 iterations) and short (< 12) ones. With ``--perf`` the compiled build's repeats run under
``perf record`` and one more line gives the share of CPU samples per library (leaf frame; libm's ``log`` counted as
FATROP's barrier, its other functions as the compiled NLP functions').
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import tempfile
from collections import defaultdict
from dataclasses import replace

import numpy as np

from testbed.bench.mpc import recorded_nlps
from testbed.control.mpc_problem import get_problem

PHASES = ("initialization", "eval_obj", "eval_grad", "eval_cv", "eval_jac", "eval_hess", "compute_sd")


def phases_of(problem, record, repeats: int) -> list[dict]:
    """One row per solve: iterations, the whole call's seconds, and FATROP's phase timers."""
    rows = []
    for _ in range(repeats):
        for w0, p, lbx, ubx in record:
            res = problem.solve("fatrop", w0, p, lbx, ubx)
            fat = problem.stats("fatrop")["fatrop"]
            row = {ph: fat[f"{ph}_time"] for ph in PHASES}
            row.update(iterations=res.iterations, total=fat["time_total"], call=res.seconds)
            rows.append(row)
    return rows


def summary(rows: list[dict]) -> dict:
    """Mean ms per solve in each phase, plus other (FATROP's remaining time) and outside (around FATROP)."""
    if not rows:
        return {"solves": 0}
    mean = {k: 1e3 * float(np.mean([r[k] for r in rows])) for k in (*PHASES, "total", "call")}
    out = {"solves": len(rows), "iterations_mean": round(float(np.mean([r["iterations"] for r in rows])), 2)}
    out["ms_per_solve"] = {k: round(mean[k], 3) for k in PHASES}
    out["ms_per_solve"]["other"] = round(mean["total"] - sum(mean[k] for k in PHASES), 3)
    out["ms_per_solve"]["outside"] = round(mean["call"] - mean["total"], 3)
    out["call_ms"] = round(mean["call"], 3)
    evals = sum(mean[k] for k in PHASES if k.startswith("eval_"))
    out["share"] = {"evaluations": round(evals / mean["call"], 3), "search_direction": round(mean["compute_sd"] / mean["call"], 3),
                    "other": round((mean["total"] - evals - mean["compute_sd"] - mean["initialization"]) / mean["call"], 3)}
    return out


def library_shares(perf_data: str) -> dict:
    """Share of samples per library (leaf frame) from ``perf report``, grouped by what the library does."""
    report = subprocess.run(["perf", "report", "-i", perf_data, "--no-children", "--sort", "dso,symbol", "--stdio", "-g", "none"],
                            capture_output=True, text=True, check=True).stdout
    groups: dict[str, float] = defaultdict(float)
    for line in report.splitlines():
        parts = line.split()
        if len(parts) < 4 or not parts[0].endswith("%"):
            continue
        share, dso, symbol = float(parts[0][:-1]), parts[1], " ".join(parts[3:])
        if "blasfeo" in dso:
            group = "timers (clock calls)" if "blasfeo_toc" in symbol or "blasfeo_tic" in symbol else "linear algebra (BLASFEO)"
        elif "fatrop.so" in dso and "nlpsol" not in dso:
            group = "FATROP (interior point, line search)"
        elif dso.startswith("libm"):
            group = "FATROP (interior point, line search)" if "log" in symbol else "NLP functions (compiled)"
        elif "tmp_casadi" in dso or "jit_tmp" in dso:
            group = "NLP functions (compiled)"
        elif "casadi" in dso:
            group = "CasADi's FATROP interface (copies, calls)"
        elif dso in ("[vdso]", "[kernel.kallsyms]"):
            group = "timers (clock calls)"
        else:
            group = "Python and the rest"
        groups[group] += share
    total = sum(groups.values())
    return {k: round(v / total, 3) for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}


def main(repeats: int = 5, perf: bool = False) -> None:
    shape, record = recorded_nlps(20, 3, {}, 2)
    for jit in (False, True):
        problem = get_problem(replace(shape, jit=jit))
        phases_of(problem, record[:5], 1)  # first calls allocate
        rows = phases_of(problem, record, repeats)
        out = {"jit": jit, "all": summary(rows), "long_ge20": summary([r for r in rows if r["iterations"] >= 20]),
               "short_lt12": summary([r for r in rows if r["iterations"] < 12])}
        print(json.dumps(out), flush=True)
    if perf:
        with tempfile.TemporaryDirectory() as tmp:
            data, nlps, ctl, ack = (os.path.join(tmp, name) for name in ("perf.data", "nlps.pkl", "ctl", "ack"))
            with open(nlps, "wb") as f:
                pickle.dump((shape, record), f)
            os.mkfifo(ctl)
            os.mkfifo(ack)
            # -D -1: start with sampling off; the child turns it on once the solver is loaded (perf's control fifo)
            subprocess.run(["perf", "record", "-q", "-F", "4999", "-D", "-1", f"--control=fifo:{ctl},{ack}", "-o", data, "--",
                            sys.executable, __file__, "--solve-only", nlps, str(repeats)],
                           check=True, stdout=subprocess.DEVNULL, env={**os.environ, "PERF_CTL": ctl, "PERF_ACK": ack})
            print(json.dumps({"jit": True, "perf_samples_by_library": library_shares(data)}))


def solve_only(nlps: str, repeats: int) -> None:
    """The compiled build's repeats alone, on the parent's recorded NLPs (what ``--perf`` records: sampling is on only
    around the solves)."""
    with open(nlps, "rb") as f:
        shape, record = pickle.load(f)
    problem = get_problem(replace(shape, jit=True))
    phases_of(problem, record[:5], 1)
    with open(os.environ["PERF_CTL"], "w") as ctl, open(os.environ["PERF_ACK"]) as ack:
        ctl.write("enable\n")
        ctl.flush()
        ack.readline()
        phases_of(problem, record, repeats)
        ctl.write("disable\n")
        ctl.flush()
        ack.readline()


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--solve-only" in args:
        solve_only(args[-2], int(args[-1]))
    else:
        numbers = [a for a in args if a.isdigit()]
        main(int(numbers[0]) if numbers else 5, perf="--perf" in args)
