"""The figures of docs/p2t_classes/README.md that come from run folders, not from `testbed report`.

    python docs/p2t_classes/analyse.py errors   RUN        # per-forecast minADE distribution per forecaster
    python docs/p2t_classes/analyse.py contacts RUN A B    # episodes where only A is at fault (vs B), contact by contact
    python docs/p2t_classes/analyse.py modes    RUN A B EPISODE...   # the partner's forecasts in the 2 s before A's contact
    python docs/p2t_classes/analyse.py pairs    RUN_A FC_A RUN_B FC_B  # paired metrics of two runs (keys after the file stem)

    python docs/p2t_classes/analyse.py short-history CSV N...   # p2t and cv-noise with histories cut to N points
    python docs/p2t_classes/analyse.py kept N                    # modes of p2t the old 0.1 floor kept, N val windows

A RUN may be FOLDER::STEM, the episodes of one scenario file only.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.stats import binomtest

from testbed.runs.forensics import classify_contacts
from testbed.runs.metrics import METRICS
from testbed.runs.record import load_arrays
from testbed.runs.results import read_records

AT_FAULT = METRICS["at_fault"].fn


def by_episode(run: str, forecaster: str) -> dict:
    """{episode: record} of a forecaster's ok episodes; the episode is the key without the scenario-file
    stem and the forecaster (scenario/controller/seed), so runs of other files and forecasters pair up.
    ``run`` may be ``FOLDER::STEM`` to take only the episodes of one scenario file (a folder can hold several)."""
    folder, _, stem = run.partition("::")
    out = {}
    for r in read_records(folder):
        parts = r.key.split("/")
        if r.status == "ok" and r.meta["forecaster"] == forecaster and stem in ("", parts[0]):
            out["/".join([parts[1], *parts[3:]])] = r
    return out


def errors(run: str) -> None:
    recs = [r for r in read_records(run.partition("::")[0]) if r.status == "ok"]
    for fc in sorted({r.meta["forecaster"] for r in recs}):
        a = np.concatenate([np.asarray(r.forecast_min_ade_m, float) for r in recs if r.meta["forecaster"] == fc])
        p75, p90, p99 = np.percentile(a, [75, 90, 99])
        print(f"| {fc} | {len(a)} | {a.mean():.3f} | {np.median(a):.3f} | {p75:.3f} | {p90:.3f} | {p99:.3f} | {(a < 0.1).mean():.2f} |")


def contacts(run: str, fa: str, fb: str) -> None:
    a, b = by_episode(run, fa), by_episode(run, fb)
    for k in sorted(k for k in a if AT_FAULT(a[k]) and k in b and not AT_FAULT(b[k])):
        cf = classify_contacts(a[k])[0]
        c = cf.contact
        print(f"| {k.split('/')[0].replace('_crossing', '')} | {c.agent_class} | {cf.partner_speed_mps:.1f} | {cf.first_seen_s:.1f} / {c.time_s:.1f} | "
              f"{cf.distance_at_first_sight_m:.1f} | {c.robot_speed_mps:.2f} | {'yes' if cf.avoidable else 'no'} | "
              f"{cf.last_avoidable_s:.1f} | {np.min(b[k].min_dist_agents_m):.2f} |")


def modes(run: str, fa: str, fb: str, episodes: list[str]) -> None:
    """Per forecast of A's first at-fault partner in the 2 s before the contact: the distance it covered
    in the next 1.2 s, and the range of the modes' predicted distance (step 3 = 1.2 s), in metres."""
    for ep in episodes:
        recs = {fc: next(r for k, r in by_episode(run, fc).items() if k.startswith(ep + "_")) for fc in (fa, fb)}
        folder = run.partition("::")[0]
        c = next(c for c in recs[fa].contacts if c.at_fault)
        for fc, rec in recs.items():
            arr = load_arrays(rec, folder)
            j = list(arr["agent_ids"]).index(c.agent_id)
            xy, starts = arr["agent_xy"], np.concatenate([[0], np.cumsum(arr["fc_rows"])])
            out = []
            for i, step in enumerate(arr["fc_step"]):
                rows = np.arange(starts[i], starts[i + 1])
                rows = rows[arr["fc_ids"][rows] == c.agent_id]
                if not (c.time_s - 2.0 <= step * rec.dt_s <= c.time_s - 0.3) or not len(rows):
                    continue
                ahead = np.linalg.norm(arr["fc_traj"][rows[0]][:, 2] - xy[step, j], axis=-1)
                true = np.linalg.norm(xy[min(step + 12, len(xy) - 1), j] - xy[step, j])
                out.append(f"t={step * rec.dt_s:.1f} true {true:.1f} modes {np.nanmin(ahead):.1f}-{np.nanmax(ahead):.1f}")
            print(ep, fc, " | ".join(out))


def pairs(run_a: str, fa: str, run_b: str, fb: str) -> None:
    a, b = by_episode(run_a, fa), by_episode(run_b, fb)
    keys = sorted(set(a) & set(b))
    ra, rb = [a[k] for k in keys], [b[k] for k in keys]
    row = [f"n={len(keys)}"]
    for name in ("success", "at_fault", "avoidable_at_fault", "timeout", "freeze_time_s", "time_to_goal_s",
                 "episode_min_ade_m"):
        m = METRICS[name].fn
        row.append(f"{name} {np.nanmean([m(r) for r in ra]):.3f} -> {np.nanmean([m(r) for r in rb]):.3f}")
    xa, xb = np.array([AT_FAULT(r) for r in ra], bool), np.array([AT_FAULT(r) for r in rb], bool)
    only_a, only_b = int((xa & ~xb).sum()), int((~xa & xb).sum())
    p = binomtest(only_a, only_a + only_b).pvalue if only_a + only_b else 1.0
    print(" | ".join(row), f"| at-fault discordant {only_a} / {only_b}, McNemar p {p:.2g}")


def short_history(csv: str, *ns: str) -> None:
    """minADE / minFDE px of p2t and cv-noise on a TrajNet-format CSV with histories cut to the last n points."""
    from forecaster.data.trajnet import read_trajnet_csv
    from forecaster.evaluate import predict_samples
    from forecaster.metrics import min_ade, min_fde
    from forecaster.registry import load_forecaster

    s = read_trajnet_csv(csv)
    for n in map(int, ns):
        xy = s.xy_px.copy()
        xy[:, : 8 - n] = np.nan
        cut = type(s)(s.meta_id, s.scene_id, s.track_id, s.frames, xy, s.meters_per_pixel, s.source, s.agent_class)
        row = []
        for name in ("p2t", "cv-noise"):
            traj, _ = predict_samples(load_forecaster(name, k=20, seed=0), cut)
            row.append(f"{name} {min_ade(traj, s.future_px):.2f} / {min_fde(traj, s.future_px):.2f}")
        print(n, len(s), " | ".join(row))


def kept(n: str) -> None:
    """How many of p2t's modes a 0.1 probability floor (plus each agent's top mode) kept, on n seeded val windows."""
    from forecaster.data import load_split
    from forecaster.evaluate import predict_samples
    from forecaster.models.p2t.ablate import seeded_subset
    from forecaster.registry import load_forecaster

    _, p = predict_samples(load_forecaster("p2t", k=20, seed=0), seeded_subset(load_split("val"), int(n), 0))
    keep = (p >= 0.1) | (p >= p.max(1, keepdims=True))
    print(f"modes kept: median {np.median(keep.sum(1)):.0f}, mean {keep.sum(1).mean():.2f}; mass kept {(p * keep).sum(1).mean():.3f}")


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {"errors": lambda: errors(*args), "contacts": lambda: contacts(*args),
     "modes": lambda: modes(args[0], args[1], args[2], args[3:]), "pairs": lambda: pairs(*args),
     "short-history": lambda: short_history(*args), "kept": lambda: kept(*args)}[cmd]()
