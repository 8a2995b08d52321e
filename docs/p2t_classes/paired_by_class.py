"""Paired in-episode accuracy by agent class, history length and speed (docs/p2t_classes/README.md, "Session 8").

The loop drives the robot with ``p2t`` and the MPC on the sdd_crossings scenario; at every forecast it issues,
``cv-noise`` predicts the same agents from the same histories (the episode's ``shadow``, as ``testbed run
--shadow`` does), and both are scored on the logged future. The per-row class, valid history length and CV speed
are what the run record does not keep, hence this script.

    python docs/p2t_classes/paired_by_class.py rows OUT.jsonl --scene deathCircle_2 gates_8 ... --episodes 6
    python docs/p2t_classes/paired_by_class.py table OUT.jsonl [OUT2.jsonl ...]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS
from forecaster.metrics import per_sample_errors
from forecaster.models.baselines import fit_velocity
from forecaster.registry import load_forecaster
from testbed.control import load_controller
from testbed.runs.episode import Episode
from testbed.scenario.loader import load_scenarios


def _rows(episode: Episode, key: str) -> list[dict]:
    """The rows of the forecast issued at this step, both forecasters scored on the same complete futures."""
    world, issued = episode.world, episode.schedule.current
    fut = world.logged_future(issued.ids, steps=HORIZON_STEPS, dt_s=FORECAST_DT_S)
    ok = np.isfinite(fut).all(axis=(1, 2))
    if not ok.any():
        return []
    hist = world.histories(issued.ids[ok], steps=HISTORY_STEPS, dt_s=FORECAST_DT_S)
    snap = world.agents_now()
    cls = snap.classes[[int(np.flatnonzero(snap.ids == i)[0]) for i in issued.ids[ok]]]
    own = per_sample_errors(issued.trajectories[ok], fut[ok])
    shadow = per_sample_errors(issued.shadow_trajectories[ok], fut[ok])
    with np.errstate(invalid="ignore"):
        speed = np.linalg.norm(fit_velocity(hist, 4), axis=-1)
    return [{"episode": key, "t": round(world.time_s, 1), "cls": str(c), "history": int(n), "speed": float(v),
             "p2t_ade": float(a), "cvn_ade": float(b)}
            for c, n, v, a, b in zip(cls, np.isfinite(hist).all(-1).sum(1), speed, own.min_ade, shadow.min_ade)]


def rows(out: str, scenes: list[str], episodes: int) -> None:
    p2t, cvn = load_forecaster("p2t", k=20, seed=0), load_forecaster("cv-noise", k=20, seed=0)
    with open(out, "w") as fh:
        for scene in scenes:
            for i, sc in enumerate(load_scenarios("scenarios/sdd_crossings.py", scenes=[scene], episodes=episodes)):
                ep = Episode(sc, p2t, load_controller("mpc"), shadow=cvn)
                while not ep.done:
                    due = ep.schedule.due(ep.world.step_index)
                    ep.prepare()
                    if due and ep.schedule.current is not None:  # no latency: the forecast just issued
                        fh.writelines(json.dumps(r) + "\n" for r in _rows(ep, f"{scene}_{i:03d}"))
                    ep.step()
                fh.flush()


def table(files: list[str]) -> None:
    recs = [json.loads(line) for f in files for line in open(f)]
    a = {k: np.array([r[k] for r in recs]) for k in recs[0]}
    speed = np.nan_to_num(a["speed"], nan=-1.0)
    groups = [("all", np.ones(len(recs), bool))] + [(f"class {c}", a["cls"] == c) for c in np.unique(a["cls"])]
    groups += [(f"history {lo}-{hi - 1} points", (a["history"] >= lo) & (a["history"] < hi)) for lo, hi in ((1, 2), (2, 8), (8, 9))]
    groups += [(f"speed {lo}-{hi} m/s", (speed >= lo) & (speed < hi)) for lo, hi in ((0, 0.3), (0.3, 2), (2, 3), (3, 99))]
    print("| rows | n | p2t minADE m | cv-noise minADE m | p2t − cv-noise | p2t closer |\n|---|---|---|---|---|---|")
    for name, m in groups:
        if m.any():
            p, c = a["p2t_ade"][m], a["cvn_ade"][m]
            print(f"| {name} | {m.sum()} | {p.mean():.3f} | {c.mean():.3f} | {p.mean() - c.mean():+.3f} | {np.mean(p < c):.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("rows")
    r.add_argument("out")
    r.add_argument("--scene", nargs="+", required=True)
    r.add_argument("--episodes", type=int, default=6)
    t = sub.add_parser("table")
    t.add_argument("files", nargs="+")
    args = ap.parse_args()
    rows(args.out, args.scene, args.episodes) if args.cmd == "rows" else table(args.files)


if __name__ == "__main__":
    main()
