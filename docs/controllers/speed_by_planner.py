"""Why one planner times out more behind a forecaster than the other: per forecaster, over the crossings both runs
finished, the share of steps in fallback (brakes and filter overrides), the share of steps stopped (< 0.05 m/s), the
mean robot speed and the share that reached the goal, MPC run against sampling run.

Usage: python docs/controllers/speed_by_planner.py MPC_RUN SAMPLING_RUN
"""
import sys

import numpy as np

from testbed.runs.results import read_records


def by_forecaster(run: str) -> dict:
    out: dict = {}
    for r in read_records(run):
        if r.status == "ok":
            out.setdefault(r.meta["forecaster"], {})[r.meta["scenario"]["name"]] = r
    return out


def figures(r) -> tuple[float, float, float, float]:
    v = np.asarray(r.robot, float)[:, 3]
    return r.fallback_steps / len(r.times_s), float(np.mean(np.abs(v) < 0.05)), float(np.mean(v)), float(r.terminated)


mpc, sampling = by_forecaster(sys.argv[1]), by_forecaster(sys.argv[2])
print("| forecaster | planner | episodes | fallback step share | stopped step share | mean speed m/s | reached goal |")
print("|---|---|---|---|---|---|---|")
for name in sorted(set(mpc) & set(sampling)):
    keys = sorted(set(mpc[name]) & set(sampling[name]))
    for planner, run in (("mpc", mpc), ("sampling", sampling)):
        f = np.mean([figures(run[name][k]) for k in keys], axis=0)
        print(f"| {name} | {planner} | {len(keys)} | {f[0]:.3f} | {f[1]:.3f} | {f[2]:.3f} | {f[3]:.3f} |")
