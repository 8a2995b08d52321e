"""Retreats: how long did the robot drive away from its goal? Per forecaster, over its timeouts and its arrivals,
the seconds in which the robot's velocity towards the goal was below -0.2 m/s, and the share of episodes with more
than 1 s of it. ``--list`` prints each timeout's retreat seconds and the nearest agent (surface distance, from the
record) while it retreated.

    python docs/controllers/session19/retreats.py RUN [--forecaster oracle] [--list]
"""

from __future__ import annotations

import argparse

import numpy as np

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records

AWAY_MPS = -0.2


def retreat_steps(rec) -> np.ndarray:
    """[K-1] steps whose displacement towards the goal is slower than ``AWAY_MPS`` (i.e. away from it)."""
    xy = rec.robot_array()[:, :2]
    to_goal = np.asarray(rec.goal, float) - xy[:-1]
    to_goal /= np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
    return np.einsum("ij,ij->i", np.diff(xy, axis=0) / rec.dt_s, to_goal) < AWAY_MPS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--forecaster", default="oracle")
    parser.add_argument("--list", action="store_true")
    args = parser.parse_args()
    seconds = {"timeouts": [], "arrivals": []}
    for rec in read_records(args.run):
        if rec.status != "ok" or rec.meta["forecaster"] != args.forecaster:
            continue
        away = retreat_steps(rec)
        late = bool(METRICS["timeout"](rec))
        seconds["timeouts" if late else "arrivals"].append(float(away.sum() * rec.dt_s))
        if late and args.list:
            near = np.asarray(rec.min_dist_agents_m, float)[1:][away[: len(rec.min_dist_agents_m) - 1]]
            print(f"{rec.meta['scenario']['name']:28s} retreat {away.sum() * rec.dt_s:4.1f} s, nearest agent meanwhile "
                  f"{near.min() if near.size else float('nan'):5.2f} m")
    for kind, s in seconds.items():
        s = np.asarray(s)
        print(f"{args.forecaster} {kind}: {len(s)}, with > 1 s of retreat: {int((s > 1.0).sum())}"
              f" ({(s > 1.0).mean() if s.size else float('nan'):.3f})")


if __name__ == "__main__":
    main()
