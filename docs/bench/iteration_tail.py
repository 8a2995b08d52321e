"""Which solves make the default MPC's iteration tail: the FATROP NLPs of closed-loop SDD crossings on non-test videos
(``--episodes`` per video, oracle and cv-noise), recorded, then each solved again and sorted by its iterations.

    OMP_NUM_THREADS=1 LOOPCAST_SDD=/path/to/sdd python docs/bench/iteration_tail.py [EPISODES]

Prints one JSON line: the iteration distribution, and for the long solves (≥ 20 iterations) against the short ones
(< 12): how far the warm start violated an inequality row (m, or m × probability weight for agent rows), how often
the solution keeps a slack > 1e-3 (a row it cannot meet), and how far the plan's positions moved from the warm start.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.bench.mpc import _RecordingProblem
from testbed.control.mpc_problem import get_problem
from testbed.runs.episode import run_episode
from testbed.scenario.loader import load_scenarios

DEV_VIDEOS = ("deathCircle_2", "deathCircle_4", "gates_4", "hyang_7", "hyang_9", "nexus_3", "nexus_4")


def record(episodes: int) -> tuple:
    data = str(resolve_data_root(None))
    scenario_file = Path(__file__).resolve().parents[2] / "scenarios" / "sdd_crossings.py"
    nlps: list = []
    for name in ("oracle", "cv-noise"):
        for scenario in load_scenarios(scenario_file, data=data, scenes=DEV_VIDEOS, episodes=episodes):
            ctrl = plugins.controller("mpc", scenario.controller_options)
            ctrl._problem = _RecordingProblem(get_problem(ctrl.shape), nlps)
            run_episode(scenario, plugins.forecaster(name), ctrl, data=data)
    return ctrl.shape, nlps


def main(episodes: int = 2) -> None:
    shape, nlps = record(episodes)
    problem = get_problem(replace(shape, jit=False))
    nlp_g = problem.solvers["fatrop"].get_function("nlp_g")  # (x, p) -> g
    rows = []
    inequality = problem.ubg > 0
    for w0, par, lbx, ubx in nlps:
        res = problem.solve("fatrop", w0, par, lbx, ubx)
        g0 = np.asarray(nlp_g(w0, par)).ravel()
        violation = float(np.max(np.maximum(-g0[inequality], 0.0), initial=0.0))
        slack = float(np.max(res.w[problem.slack_idx.ravel()])) if res.ok else np.nan
        moved = float(np.max(np.abs(res.w[problem.x_idx[:, :2]] - w0[problem.x_idx[:, :2]]))) if res.ok else np.nan
        rows.append((res.iterations if res.ok else problem.shape.max_iter, violation, slack, moved))
    a = np.asarray(rows)
    out = {"solves": len(a), "iterations_mean": round(float(a[:, 0].mean()), 2),
           "iterations_p95": float(np.percentile(a[:, 0], 95)), "iterations_p99": float(np.percentile(a[:, 0], 99))}
    for name, mask in (("long_ge20", a[:, 0] >= 20), ("short_lt12", a[:, 0] < 12)):
        out[name] = {"solves": int(mask.sum()), "warm_start_violation_median": round(float(np.median(a[mask, 1])), 3),
                     "slack_kept_share": round(float(np.nanmean(a[mask, 2] > 1e-3)), 2),
                     "plan_moved_median_m": round(float(np.nanmedian(a[mask, 3])), 3)}
    print(json.dumps(out))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
