"""Which agent classes make up the at-fault gap between two forecasters on the same crossings (docs/history/issue13.md, session 10).

For each pair of episodes (same scenario, both forecasters), the classes of the partners in at-fault contacts of
each: an episode counts for a class where the first forecaster's robot is at fault with an agent of that class and
the second's is not (and the other way round). The any-class row is the run report's discordant at-fault count.

    python docs/p2t_classes/atfault_by_class.py RUN_DIR [RUN_DIR ...] [--pair FIRST SECOND]  # default: p2t cv-noise
"""

import sys
from collections import Counter, defaultdict

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records


def at_fault_classes(runs: list[str]) -> dict[str, dict[str, set[str]]]:
    """forecaster -> scenario name -> the classes of its at-fault partners (empty: no at-fault contact)."""
    out: dict[str, dict[str, set[str]]] = defaultdict(dict)
    for rec in (r for run in runs for r in read_records(run)):
        if rec.status == "ok":
            classes = {c.agent_class for c in rec.contacts if c.kind == "agent" and c.at_fault}
            assert bool(classes) == bool(METRICS["at_fault"].fn(rec))  # the report's at-fault, no second formula
            out[rec.meta["forecaster"]][rec.meta["scenario"]["name"]] = classes
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    runs, (first, second) = (args[:args.index("--pair")], args[args.index("--pair") + 1:]) if "--pair" in args \
        else (args, ("p2t", "cv-noise"))
    by = at_fault_classes(runs)
    keys = sorted(set(by[first]) & set(by[second]))
    a, b = by[first], by[second]
    only_a, only_b = Counter(), Counter()
    for k in keys:
        only_a.update(a[k] - b[k])
        only_b.update(b[k] - a[k])
    print(f"{len(keys)} paired episodes; at-fault episodes: {first} {sum(bool(a[k]) for k in keys)}, "
          f"{second} {sum(bool(b[k]) for k in keys)}")
    print(f"| partner class | at-fault episodes {first} / {second} | {first} only | {second} only |")
    print("|---|---|---|---|")
    for cls in sorted(set(only_a) | set(only_b) | {c for k in keys for c in a[k] | b[k]}):
        n_a, n_b = sum(cls in a[k] for k in keys), sum(cls in b[k] for k in keys)
        print(f"| {cls} | {n_a} / {n_b} | {only_a[cls]} | {only_b[cls]} |")
    print(f"| any | {sum(bool(a[k]) for k in keys)} / {sum(bool(b[k]) for k in keys)} | "
          f"{sum(bool(a[k]) and not b[k] for k in keys)} | {sum(bool(b[k]) and not a[k] for k in keys)} |")
