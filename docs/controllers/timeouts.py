"""Which timeouts could a robot have avoided? Per forecaster: the timeouts, and how many of them a wait-and-go robot on
the straight start-goal line would have turned into arrivals (testbed/runs/arrival.py), judged three ways: within the
robot's limits (the report's ``avoidable_timeout``), and at a controller's own cruise speed, without and with its
clearance, and with that clearance also kept at rest (no agent may run into the waiting robot). ``--list`` prints each timeout: how far from the goal it ended and when the line robot arrives.

    python docs/controllers/timeouts.py RUN [--speed 1.0] [--clearance 0.2] [--forecaster oracle] [--list]

The defaults are the MPC's ``ref_speed_mps`` and ``safety_margin_m``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np

from testbed.control.mpc_options import MPCOptions
from testbed.runs.arrival import line_arrival
from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--speed", type=float, default=MPCOptions().ref_speed_mps, help="the cruise speed (m/s)")
    parser.add_argument("--clearance", type=float, default=MPCOptions().safety_margin_m, help="surface clearance (m)")
    parser.add_argument("--forecaster", nargs="*", default=None)
    parser.add_argument("--list", action="store_true")
    args = parser.parse_args()
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for rec in read_records(args.run):
        fc = rec.meta["forecaster"]
        if rec.status != "ok" or (args.forecaster and fc not in args.forecaster):
            continue
        c = counts[fc]
        c["episodes"] += 1
        if not METRICS["timeout"](rec):
            continue
        c["timeouts"] += 1
        limits = line_arrival(rec)
        cruise = line_arrival(rec, speed_mps=args.speed)
        careful = line_arrival(rec, speed_mps=args.speed, clearance_m=args.clearance)
        c["avoidable (limits)"] += limits.arrives
        c[f"at {args.speed:g} m/s"] += cruise.arrives
        c[f"at {args.speed:g} m/s, {args.clearance:g} m clear"] += careful.arrives
        c[f"at {args.speed:g} m/s, {args.clearance:g} m clear, untouched at rest"] += line_arrival(
            rec, speed_mps=args.speed, clearance_m=args.clearance, touch_at_rest=False).arrives
        if args.list:
            end = float(np.linalg.norm(rec.robot_array()[-1, :2] - np.asarray(rec.goal)))
            print(f"{fc:12s} {rec.meta['scenario']['name']:28s} duration {rec.duration_s:4.1f} s, ended {end:4.1f} m "
                  f"from the goal; line robot arrives at {limits.arrival_s:5.1f} / {cruise.arrival_s:5.1f} / "
                  f"{careful.arrival_s:5.1f} s")
    for fc, c in counts.items():
        print(json.dumps({"forecaster": fc, **c}))


if __name__ == "__main__":
    main()
