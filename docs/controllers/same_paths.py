"""Do two runs drive the same robot? For the episodes both runs hold (paired by scenario name and forecaster), how
many robot state sequences are identical to the last bit, the largest difference, and the controller's median time
per step in each run (the median over episodes of each episode's median).

Usage: python docs/controllers/same_paths.py RUN_A RUN_B
"""
import sys

import numpy as np

from testbed.runs.results import read_records


def by_episode(run: str) -> dict:
    return {(r.meta["scenario"]["name"], r.meta["forecaster"]): r for r in read_records(run) if r.status == "ok"}


a, b = by_episode(sys.argv[1]), by_episode(sys.argv[2])
common = sorted(set(a) & set(b))
diff = [float(np.max(np.abs(np.asarray(a[k].robot) - np.asarray(b[k].robot)))) if len(a[k].robot) == len(b[k].robot)
        else np.inf for k in common]
ms = [float(np.median([np.median(run[k].controller_ms) for k in common])) for run in (a, b)]
print(f"{len(common)} episodes; identical robot paths: {sum(d == 0 for d in diff)}; largest difference: {max(diff):.3g}"
      f" (inf: different lengths); controller ms per step, median of episode medians: {ms[0]:.2f} -> {ms[1]:.2f}")
