"""Contact by contact, what a controller change did to the same episodes: per forecaster, how many robot paths
changed, the crossings that lost or gained an at-fault contact (the partner's class and the robot's speed at each
contact), and the crossings that gained a contact where there was none (how many at rest, the median robot speed at
the first new contact, the partners' classes). At fault and "any contact" are the run report's metrics
(``testbed.runs.metrics.METRICS``); episodes pair as in ``before_after.py``.

Usage: python docs/controllers/changed_contacts.py BEFORE_RUN AFTER_RUN [FORECASTER ...]
"""
import sys
from collections import Counter

import numpy as np

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records
from testbed.world.contacts import AT_FAULT_SPEED_MPS


def by_forecaster(run: str) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for rec in read_records(run):
        if rec.status == "ok":
            out.setdefault(rec.meta["forecaster"], {})[rec.meta["scenario"]["name"]] = rec
    return out


def agent_contacts(rec) -> list:
    return [c for c in rec.contacts if c.kind == "agent"]


before, after = by_forecaster(sys.argv[1]), by_forecaster(sys.argv[2])
at_fault, any_contact = METRICS["at_fault"].fn, METRICS["collision"].fn
for name in sys.argv[3:] or sorted(set(before) & set(after)):
    keys = sorted(set(before.get(name, {})) & set(after.get(name, {})))
    pairs = [(k, before[name][k], after[name][k]) for k in keys]
    moved = sum(not np.array_equal(np.asarray(a.robot), np.asarray(b.robot)) for _, a, b in pairs)
    print(f"## {name}: {len(keys)} paired episodes, robot paths changed in {moved}")
    for k, a, b in pairs:
        if at_fault(a) != at_fault(b):
            cs = ", ".join(f"{c.agent_class} at {c.robot_speed_mps:.2f} m/s{' (at fault)' if c.at_fault else ''}"
                           for c in agent_contacts(b))
            print(f"  {'lost' if at_fault(a) else 'GAINED'} at-fault: {k}  [after: {cs or 'no contact'}]")
    new = [agent_contacts(b)[0] for _, a, b in pairs if not any_contact(a) and any_contact(b) and agent_contacts(b)]
    speeds = np.array([c.robot_speed_mps for c in new])
    gone = int(sum(any_contact(a) and not any_contact(b) for _, a, b in pairs))
    print(f"  contacts: {len(new)} crossings gain one, {gone} lose one", end="")
    if new:
        print(f"; of the new: {int((speeds <= AT_FAULT_SPEED_MPS).sum())} with the robot at rest, median robot speed "
              f"{np.median(speeds):.2f} m/s, at fault {sum(c.at_fault for c in new)}, partners {dict(Counter(c.agent_class for c in new))}")
    else:
        print()
