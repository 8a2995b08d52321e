"""Which timeouts could a robot have avoided, judged four ways? Per forecaster: the timeouts, and how many of them a
wait-and-go robot on the straight start-goal line would have turned into arrivals (``testbed audit --timeouts``,
testbed/runs/arrival.py): within the robot's limits (the report's ``avoidable_timeout``), at a controller's own cruise
speed, with its clearance as well, and with that clearance kept at rest too (no agent may run into the waiting
robot). ``--list`` prints each timeout with the line robot's arrival time under the first three.

    python docs/controllers/timeouts.py RUN [--speed 1.0] [--clearance 0.2] [--forecaster oracle] [--list]

The defaults are the MPC's ``ref_speed_mps`` and ``safety_margin_m``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

from testbed.control.mpc_options import MPCOptions
from testbed.runs.audit import audit_timeout
from testbed.runs.results import read_records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--speed", type=float, default=MPCOptions().ref_speed_mps, help="the cruise speed (m/s)")
    parser.add_argument("--clearance", type=float, default=MPCOptions().safety_margin_m, help="surface clearance (m)")
    parser.add_argument("--forecaster", nargs="*", default=None)
    parser.add_argument("--list", action="store_true")
    args = parser.parse_args()
    standards = {"avoidable (limits)": {}, f"at {args.speed:g} m/s": {"speed_mps": args.speed},
                 f"at {args.speed:g} m/s, {args.clearance:g} m clear": {"speed_mps": args.speed, "clearance_m": args.clearance},
                 f"at {args.speed:g} m/s, {args.clearance:g} m clear, untouched at rest":
                     {"speed_mps": args.speed, "clearance_m": args.clearance, "touch_at_rest": False}}
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for rec in read_records(args.run):
        fc = rec.meta["forecaster"]
        if rec.status != "ok" or (args.forecaster and fc not in args.forecaster):
            continue
        counts[fc]["episodes"] += 1
        audits = [audit_timeout(rec, **kw) for kw in standards.values()]
        if audits[0] is None:
            continue
        counts[fc]["timeouts"] += 1
        for name, a in zip(standards, audits):
            counts[fc][name] += a.avoidable
        if args.list:
            a = audits[0]
            print(f"{fc:12s} {a.episode:28s} duration {a.duration_s:4.1f} s, ended {a.end_distance_m:4.1f} m from the "
                  f"goal; line robot arrives at " + " / ".join(f"{b.line_arrival_s:5.1f}" for b in audits[:3]) + " s")
    for fc, c in counts.items():
        print(json.dumps({"forecaster": fc, **c}))


if __name__ == "__main__":
    main()
