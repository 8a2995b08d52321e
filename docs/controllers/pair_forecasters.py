"""Two forecasters paired on the same crossings of one run: Δ (A − B) with its 95 % paired bootstrap CI, the discordant
counts and the exact McNemar p (unadjusted), for success, at-fault, any contact and timeout; the run report's own
functions (``testbed report --reference B`` gives the same, Holm-adjusted across the run's forecasters).

Usage: python docs/controllers/pair_forecasters.py RUN A B
"""
import sys

import numpy as np

from testbed.runs.metrics import METRICS
from testbed.runs.paired import mcnemar_exact, paired_bootstrap
from testbed.runs.results import read_records

run, a, b = sys.argv[1], sys.argv[2], sys.argv[3]
by_name: dict[str, dict[str, object]] = {}
for rec in read_records(run):
    if rec.status == "ok":
        by_name.setdefault(rec.meta["forecaster"], {})[rec.meta["scenario"]["name"]] = rec
keys = sorted(set(by_name[a]) & set(by_name[b]))
for metric in ("success", "at_fault", "collision", "timeout"):
    x = np.array([METRICS[metric].fn(by_name[a][k]) for k in keys], float)
    y = np.array([METRICS[metric].fn(by_name[b][k]) for k in keys], float)
    d, lo, hi = paired_bootstrap(x, y)
    p, only_a, only_b = mcnemar_exact(x, y)
    print(f"{a} − {b} {metric} ({len(keys)} crossings): {d:+.3f} [{lo:+.3f}, {hi:+.3f}] ({only_a} / {only_b}, p {p:.2g})")
