"""What the controller did instead of its plan, before and after a change, on the same crossings: per forecaster,
the steps whose first planned step cut deeper into an agent's disc (``infeasible_steps``: the brake acted), the
solver failures (the first solve failed: FATROP reached ``max_iter``), the fallback steps (brake fallbacks and
safety-filter overrides) and the steps in all, summed over the crossings both runs hold. Session 20 reads the
iteration budget's cost from it.

    python docs/controllers/session20/fallbacks.py BEFORE_RUN AFTER_RUN [FORECASTER ...]
"""

from __future__ import annotations

import json
import sys

from testbed.runs.results import read_records

COUNTS = ("infeasible_steps", "solver_failures", "fallback_steps")


def by_episode(run: str) -> dict[tuple[str, str], object]:
    return {(r.meta["forecaster"], r.meta["scenario"]["name"]): r for r in read_records(run) if r.status == "ok"}


def totals(records: list) -> dict[str, int]:
    out = {name: sum(getattr(r, name) for r in records) for name in COUNTS}
    out["steps"] = sum(len(r.commands) for r in records)  # the steps the report's fallback_rate divides by
    return out


def main(before_run: str, after_run: str, names: list[str]) -> None:
    before, after = by_episode(before_run), by_episode(after_run)
    for name in names or sorted({f for f, _ in before} & {f for f, _ in after}):
        keys = sorted(k for k in before.keys() & after.keys() if k[0] == name)
        if keys:
            print(json.dumps({"forecaster": name, "crossings": len(keys), "before": totals([before[k] for k in keys]),
                              "after": totals([after[k] for k in keys])}))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
