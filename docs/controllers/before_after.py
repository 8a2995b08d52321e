"""Before / after a controller change on the same episodes: per forecaster, the paired rates, the exact
McNemar test on at-fault, on success and on any contact (the same functions as the run report), mean freeze time,
mean detour (metres that gained nothing towards the goal) and the controller's median p95 time per step.

Usage: python docs/controllers/before_after.py BEFORE_RUN AFTER_RUN [FORECASTER ...]
"""
import sys
from collections import defaultdict

import numpy as np

from testbed.runs.metrics import METRICS
from testbed.runs.paired import mcnemar_exact, paired_bootstrap
from testbed.runs.results import read_records

RATES = ("success", "at_fault", "avoidable_at_fault", "timeout", "collision")


def by_forecaster(run: str) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = defaultdict(dict)
    for rec in read_records(run):
        if rec.status == "ok":
            out[rec.meta["forecaster"]][rec.meta["scenario"]["name"]] = rec  # pairs across scenario files too
    return out


before, after = by_forecaster(sys.argv[1]), by_forecaster(sys.argv[2])
names = sys.argv[3:] or sorted(set(before) & set(after))
print("| forecaster | episodes | success | at-fault | avoidable at-fault | timeout | collision | freeze s | "
      "detour m | controller p95 ms | Δ at-fault [95% CI] (worse/better, p) | Δ success (worse/better, p) | "
      "Δ collision (worse/better, p) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for name in names:
    keys = sorted(set(before.get(name, {})) & set(after.get(name, {})))
    if not keys:
        continue
    col = {m: (np.array([METRICS[m].fn(before[name][k]) for k in keys], float),
               np.array([METRICS[m].fn(after[name][k]) for k in keys], float)) for m in RATES + ("freeze_time_s", "detour_m", "controller_p95_ms")}
    cells = [f"{col[m][0].mean():.3f} → {col[m][1].mean():.3f}" for m in RATES]
    cells.append(f"{np.nanmean(col['freeze_time_s'][0]):.2f} → {np.nanmean(col['freeze_time_s'][1]):.2f}")
    cells.append(f"{np.nanmean(col['detour_m'][0]):.2f} → {np.nanmean(col['detour_m'][1]):.2f}")
    cells.append(f"{np.nanmedian(col['controller_p95_ms'][0]):.1f} → {np.nanmedian(col['controller_p95_ms'][1]):.1f}")
    d, lo, hi = paired_bootstrap(col["at_fault"][1], col["at_fault"][0])
    p, b, c = mcnemar_exact(col["at_fault"][1], col["at_fault"][0])
    ps, bs, cs = mcnemar_exact(col["success"][0], col["success"][1])
    cells.append(f"{d:+.3f} [{lo:+.3f}, {hi:+.3f}] ({b}/{c}, p {p:.2g})")
    cells.append(f"{col['success'][1].mean() - col['success'][0].mean():+.3f} ({bs}/{cs}, p {ps:.2g})")
    pc, bc, cc = mcnemar_exact(col["collision"][1], col["collision"][0])
    cells.append(f"{col['collision'][1].mean() - col['collision'][0].mean():+.3f} ({bc}/{cc}, p {pc:.2g})")
    print(f"| {name} | {len(keys)} | " + " | ".join(cells) + " |")
