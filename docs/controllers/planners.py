"""Do the forecasters rank the same under both planners? For each forecaster, the MPC and the sampling MPC
on the same crossings (paired by scenario), with the rates and the ctrl step times of each.

Usage: python docs/controllers/planners.py MPC_RUN SAMPLING_RUN
"""
import sys
from collections import defaultdict

import numpy as np

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records

COLUMNS = ("success", "at_fault", "avoidable_at_fault", "collision", "timeout", "freeze_time_s", "controller_p50_ms",
           "controller_p95_ms", "fallback_rate", "mean_speed_mps", "detour_m")


def by_forecaster(run: str) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = defaultdict(dict)
    for rec in read_records(run):
        if rec.status == "ok":
            out[rec.meta["forecaster"]][rec.meta["scenario"]["name"]] = rec
    return out


mpc, sampling = by_forecaster(sys.argv[1]), by_forecaster(sys.argv[2])
print("| forecaster | planner | episodes | " + " | ".join(COLUMNS) + " |")
print("|---|---|---|" + "---|" * len(COLUMNS))
for name in sorted(set(mpc) & set(sampling)):
    keys = sorted(set(mpc[name]) & set(sampling[name]))
    for planner, run in (("mpc", mpc), ("sampling", sampling)):
        vals = [np.nanmean([METRICS[c].fn(run[name][k]) for k in keys]) for c in COLUMNS]
        print(f"| {name} | {planner} | {len(keys)} | " + " | ".join(f"{v:.3f}" if i < 5 or i > 7 else f"{v:.2f}" for i, v in enumerate(vals)) + " |")
