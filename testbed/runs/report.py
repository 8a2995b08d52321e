"""Run-folder outputs: summary.json/.csv/.md (the side-by-side table) and PNG plots, rebuilt from episodes.jsonl."""

from __future__ import annotations

import csv
import json
import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from testbed.runs import provenance
from testbed.runs.metrics import METRICS, Aggregate, aggregate, episode_metrics, spearman
from testbed.runs.paired import DEFAULT_REFERENCE, compare
from testbed.runs.report_paired import PLACEMENT_FILE, paired_markdown, plot_paired, write_paired_csv
from testbed.runs.record import EpisodeRecord
from testbed.runs.results import read_records

# The side-by-side table's columns after the open-loop ones: every registered metric with table=True.
TABLE_METRICS = tuple(m for m in METRICS.values() if m.table)
PLOT_METRICS = ("success", "collision", "at_fault", "min_distance_m", "min_ttc_s", "intrusion_time", "time_to_goal_s",
                "freeze_time_s")


def _fmt(value: float, fmt: str) -> str:
    return "–" if value is None or (isinstance(value, float) and not math.isfinite(value)) else fmt.format(value)


def _ci(a: Aggregate, fmt: str) -> str:
    if a.n == 0 or not math.isfinite(a.mean):
        return "–"
    return f"{_fmt(a.mean, fmt)} [{_fmt(a.lo, fmt)}, {_fmt(a.hi, fmt)}]"


def summarize_run(run_dir: str | Path, data: str | Path | None = None, trajnet: bool = True,
                  reference: str = DEFAULT_REFERENCE, trajnet_split: str = "test") -> dict:
    """Aggregate per forecaster, compare every forecaster with ``reference`` on the paired episodes, break the
    safety metrics down by encounter; write summary.json/.csv/.md, paired.csv and plots; return the summary.
    ``trajnet_split``: the TrajNet split of the open-loop column (``test``, or ``val`` while still choosing)."""
    from testbed.runs.report_paired import encounter_summary
    from testbed.runs.openloop import SKIPPED, trajnet_test_table

    run_dir = Path(run_dir)
    records = read_records(run_dir)
    if not records:
        raise FileNotFoundError(f"{run_dir}/episodes.jsonl has no episodes")
    by_fc: dict[str, list[EpisodeRecord]] = defaultdict(list)
    for r in records:
        by_fc[r.meta.get("forecaster", "?")].append(r)
    cache = {r.key: episode_metrics(r) for r in records if r.ok}  # each episode's metrics computed once
    checkpoints = {fc: next((r.meta["forecaster_checkpoint"] for r in recs if r.meta.get("forecaster_checkpoint")), None)
                   for fc, recs in by_fc.items()}
    tj = trajnet_test_table(sorted(by_fc, key=_order), data, checkpoints, trajnet_split) if trajnet else SKIPPED
    rows = {}
    for fc, recs in sorted(by_fc.items(), key=lambda kv: _order(kv[0])):
        failures = Counter(r.reason.split(":")[0] if r.reason else "?" for r in recs if not r.ok)
        agg = aggregate(recs, cache)
        rows[fc] = {
            "episodes": len(recs), "ok": sum(r.ok for r in recs), "failed": sum(not r.ok for r in recs),
            "failure_reasons": dict(failures),
            "failure_examples": sorted({r.reason for r in recs if not r.ok})[:5],
            "trajnet_test": tj.scores.get(fc), "trajnet_test_error": tj.errors.get(fc),
            "metrics": {k: vars(v) for k, v in agg.items()},
            "shadow": next((r.meta["shadow_forecaster"] for r in recs if r.meta.get("shadow_forecaster")), None),
        }
    metas = [r.meta for r in records]
    summary = {
        "run_dir": str(run_dir),
        "loopcast_version": metas[0].get("loopcast_version"),
        "scenario_files": sorted({(m.get("scenario_file"), m.get("scenario_hash")) for m in metas if m.get("scenario_file")}),
        "forecasters": {fc: {"checkpoint": next((m.get("forecaster_checkpoint") for m in (r.meta for r in recs)), None)}
                        for fc, recs in by_fc.items()},
        "seeds": sorted({m.get("seed") for m in metas if m.get("seed") is not None}),
        "scenes": sorted({m.get("scene_id") for m in metas if m.get("scene_id")}),
        "identical_episodes": _same_scenarios(by_fc),
        "rows": rows,
        "trajnet_source": tj.line,
        "trajnet_split": trajnet_split,  # the rows' "trajnet_test" figures are of this split
    }
    summary["spearman_minade_vs_atfault"] = _spearman(rows)
    summary["paired"] = compare(records, reference, cache=cache)
    summary["encounters"] = encounter_summary(records, cache)
    placement = run_dir / PLACEMENT_FILE
    summary["placement"] = json.loads(placement.read_text()) if placement.is_file() else None
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    _write_csv(run_dir / "summary.csv", rows)
    write_paired_csv(run_dir / "paired.csv", summary["paired"])
    (run_dir / "summary.md").write_text(provenance.header_md(run_dir, summary, data) + markdown_table(summary) + "\n\n"
                                        + paired_markdown(summary) + "\n")
    plot_run(run_dir, summary)
    plot_paired(run_dir, summary)
    return summary


def _order(name: str) -> tuple[int, str]:
    known = ["static", "cv", "cv-noise", "p2t", "oracle", "oracle-dense"]
    return (known.index(name) if name in known else len(known) - 0.5, name)


def _same_scenarios(by_fc: dict[str, list[EpisodeRecord]]) -> bool:
    sets = [{r.key.split("/")[1] + "/" + r.key.split("/")[-1] for r in recs} for recs in by_fc.values()]
    return all(s == sets[0] for s in sets)


def _spearman(rows: dict) -> dict:
    names = [fc for fc, r in rows.items() if r["trajnet_test"] is not None]
    ade = np.array([rows[fc]["trajnet_test"]["min_ade_px"] for fc in names])
    fault = np.array([rows[fc]["metrics"]["at_fault"]["mean"] for fc in names])
    ep_ade = np.array([rows[fc]["metrics"]["episode_min_ade_m"]["mean"] for fc in rows])
    ep_fault = np.array([rows[fc]["metrics"]["at_fault"]["mean"] for fc in rows])
    return {"trajnet_minade_px": spearman(ade, fault), "episode_minade_m": spearman(ep_ade, ep_fault),
            "forecasters": names}


def trajnet_label(summary: dict) -> str:
    """"TrajNet" for the test split (the paper's protocol), "TrajNet val" when the report scored the validation videos."""
    split = summary.get("trajnet_split", "test")
    return "TrajNet" if split == "test" else f"TrajNet {split}"


def markdown_table(summary: dict) -> str:
    head = ["forecaster", "episodes ok/failed", f"{trajnet_label(summary)} minADE/minFDE px", "episode minADE/minFDE m"] + [m.title for m in TABLE_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for fc, row in summary["rows"].items():
        m = {k: Aggregate(**v) for k, v in row["metrics"].items()}
        tj = row["trajnet_test"]
        tj_s = f"{tj['min_ade_px']:.2f} / {tj['min_fde_px']:.2f} (K={tj['k']})" if tj else trajnet_missing(row)
        ep_s = f"{_fmt(m['episode_min_ade_m'].mean, '{:.2f}')} / {_fmt(m['episode_min_fde_m'].mean, '{:.2f}')}"
        if row.get("shadow") and m["shadow_min_ade_m"].n:
            ep_s += f" ({row['shadow']}: {_fmt(m['shadow_min_ade_m'].mean, '{:.2f}')} / {_fmt(m['shadow_min_fde_m'].mean, '{:.2f}')})"
        cells = [fc, f"{row['ok']}/{row['failed']}", tj_s, ep_s]
        for spec in TABLE_METRICS:
            cells.append(_ci(m[spec.name], spec.fmt) if spec.ci else _fmt(m[spec.name].mean, spec.fmt))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Marginal means over ok episodes with 95% bootstrap CIs in brackets, per row only: overlapping marginal "
                 "intervals say nothing about a difference, since every forecaster drives the same episodes; compare "
                 "forecasters with the paired table below. "
                 f"Identical episodes for every forecaster: {summary.get('identical_episodes')}.")
    if any(r.get("shadow") for r in summary["rows"].values()):
        lines.append("In brackets after the episode minADE/minFDE: the `--shadow` forecaster's, on the very same forecast "
                     "requests (same agents, histories and robot path; the controller never saw it).")
    if summary.get("trajnet_source"):
        lines.append(summary["trajnet_source"])
    fails = {fc: r for fc, r in summary["rows"].items() if r["failed"]}
    if fails:  # counted by reason (the part before the first colon), then examples
        lines.append("Failures by reason: " + "; ".join(
            f"{fc}: " + ", ".join(f"{why} ×{n}" for why, n in sorted(r["failure_reasons"].items(), key=lambda kv: -kv[1]))
            for fc, r in fails.items()) + ". Examples: " + "; ".join(f"{fc}: {', '.join(r['failure_examples'][:2])}"
                                                                    for fc, r in fails.items()))
    return "\n".join(lines)


def trajnet_missing(row: dict) -> str:
    """The TrajNet cell of a row without figures: "–", with the reason when the evaluation failed."""
    err = row.get("trajnet_test_error")
    return f"– ({' '.join(err.replace('|', '/').split())})" if err else "–"


def _write_csv(path: Path, rows: dict) -> None:
    metrics = sorted(next(iter(rows.values()))["metrics"])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["forecaster", "episodes", "ok", "failed", "trajnet_min_ade_px", "trajnet_min_fde_px", "trajnet_error"]
                   + [f"{m}{s}" for m in metrics for s in ("", "_lo", "_hi")])
        for fc, row in rows.items():
            tj = row["trajnet_test"] or {}
            w.writerow([fc, row["episodes"], row["ok"], row["failed"], tj.get("min_ade_px"), tj.get("min_fde_px"),
                        row.get("trajnet_test_error")] + [row["metrics"][m][s] for m in metrics for s in ("mean", "lo", "hi")])


def plot_run(run_dir: Path, summary: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["rows"]
    names = list(rows)
    fig, axes = plt.subplots(2, 4, figsize=(16, 7))
    for ax, metric in zip(axes.flat, PLOT_METRICS):
        a = [rows[n]["metrics"][metric] for n in names]
        mean = np.array([x["mean"] for x in a], float)
        err = np.array([[x["mean"] - x["lo"], x["hi"] - x["mean"]] for x in a], float).T
        ax.bar(names, np.nan_to_num(mean), yerr=np.nan_to_num(err), capsize=4, color="tab:blue", alpha=0.8)
        ax.set_title(metric)
        ax.tick_params(axis="x", rotation=30)
    fig.suptitle("closed-loop metrics by forecaster (mean, 95% bootstrap CI)")
    fig.tight_layout()
    fig.savefig(run_dir / "metrics_by_forecaster.png", dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for n in names:
        tj = rows[n]["trajnet_test"]
        if tj is None:
            continue
        fa = rows[n]["metrics"]["at_fault"]
        ax.errorbar(tj["min_ade_px"], fa["mean"], yerr=[[fa["mean"] - fa["lo"]], [fa["hi"] - fa["mean"]]], fmt="o", capsize=4)
        ax.annotate(n, (tj["min_ade_px"], fa["mean"]), textcoords="offset points", xytext=(5, 5))
    split = summary.get("trajnet_split", "test")
    ax.set_xlabel(f"TrajNet {split} minADE (px, K=20)")
    ax.set_ylabel("at-fault collision rate (marginal, 95% CI)")
    ax.set_title("open-loop accuracy vs closed-loop safety")
    fig.tight_layout()
    fig.savefig(run_dir / "openloop_vs_atfault.png", dpi=90)
    plt.close(fig)
