"""The crossings a forecaster no longer completes after a controller change, with the steps it braked for a plan
that cut in (``infeasible_steps``) and its fallback steps, before, under a middle run, and after. Session 21:
p2t's lost arrivals under the real-time MPC, against session 18's converged run and session 20's budget alone.

    python docs/controllers/session21/lost_arrivals.py runs/head18 runs/head20 runs/head21 p2t
"""

from __future__ import annotations

import sys

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records


def by_name(run: str, forecaster: str) -> dict[str, object]:
    return {r.meta["scenario"]["name"]: r for r in read_records(run) if r.meta["forecaster"] == forecaster and r.ok}


def main(before_run: str, middle_run: str, after_run: str, forecaster: str) -> None:
    success = METRICS["success"]
    before, middle, after = (by_name(r, forecaster) for r in (before_run, middle_run, after_run))
    keys = sorted(before.keys() & middle.keys() & after.keys())
    lost = [k for k in keys if success(before[k]) > success(after[k])]
    gained = [k for k in keys if success(before[k]) < success(after[k])]
    print(f"{forecaster}: {len(keys)} crossings, {len(lost)} arrivals lost, {len(gained)} gained; "
          f"{sum(success(middle[k]) < success(before[k]) for k in lost)} of the lost also lost in the middle run")
    for k in lost:
        runs = (before[k], middle[k], after[k])
        print(f"{k:24s} middle success {success(middle[k]):.0f}; braked for a cut-in {[r.infeasible_steps for r in runs]}; "
              f"fallback steps {[r.fallback_steps for r in runs]}; {'timeout' if not after[k].terminated else 'contact'}")


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(*sys.argv[1:])
