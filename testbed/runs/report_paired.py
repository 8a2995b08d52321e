"""The report's paired and encounter parts: summary.md sections, paired.csv and the paired-difference plot.

Kept apart from report.py (the marginal table) so each stays one concept; also the encounter breakdown
(``encounter_summary``) that the encounter rule (testbed/runs/encounters.py) feeds.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from testbed.runs.encounters import CRUISE_SPEED_MPS, ENCOUNTER_DISTANCE_M, encounters
from testbed.runs.metrics import METRICS, bootstrap_ci, episode_metrics
from testbed.runs.record import EpisodeRecord

PLACEMENT_FILE = "placement.json"  # written by the CLI: slots the scenario files could not place
PAIRED_COLUMNS = ("success", "collision", "at_fault", "min_distance_m", "min_ttc_s", "intrusion_time", "time_to_goal_s")
BREAKDOWN_COLUMNS = ("success", "collision", "at_fault", "min_distance_m", "min_ttc_s", "intrusion_time")


def _num(x: float | None, fmt: str = "{:+.3f}") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def _p(x: float | None) -> str:
    return "–" if x is None else (f"{x:.2g}" if x >= 0.001 else "<0.001")


def _diff_cell(m: dict) -> str:
    cell = f"{_num(m['diff'])} [{_num(m['lo'])}, {_num(m['hi'])}]"
    if m["kind"] == "rate":
        b, c = m["discordant"]
        cell += f" {b}/{c}, p {_p(m['p'])}, Holm {_p(m['p_holm'])}"
    return cell


def paired_markdown(summary: dict) -> str:
    """The paired table (Δ vs the reference), one verdict line per pair, then the encounter breakdown."""
    paired = summary.get("paired") or {}
    ref = paired.get("reference", "?")
    lines = [f"### Paired comparison against `{ref}`", ""]
    if not paired.get("pairs"):
        fcs = ", ".join(summary.get("rows", {}))
        lines.append(f"No paired comparison: the reference `{ref}` is not among this run's forecasters ({fcs}); "
                     "pick one with `--reference NAME`.")
    else:
        head = ["forecaster", "paired episodes"] + [f"Δ {METRICS[n].title}" for n in PAIRED_COLUMNS] + ["min detectable Δ at-fault"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for p in paired["pairs"]:
            cells = [p["forecaster"], str(p["n"])] + [_diff_cell(p["metrics"][n]) for n in PAIRED_COLUMNS]
            lines.append("| " + " | ".join(cells + [_num(p["mdd_at_fault"], "{:.3f}")]) + " |")
        lines += ["", f"Δ = forecaster − `{ref}` over the episodes both finished (rates: share of episodes; "
                  "[95% paired bootstrap CI]; b/c = discordant episodes (only this forecaster / only the reference); "
                  "exact McNemar p, Holm-corrected across forecasters). Min detectable Δ: the smallest at-fault "
                  "difference detectable at 80% power (α = 0.05) with the observed discordance (Connor 1987).", ""]
        lines += [f"* {p['verdict']}" for p in paired["pairs"]]
        lines += ["", scene_markdown(paired)]
    lines += ["", encounter_markdown(summary)]
    return "\n".join(lines)


def scene_markdown(paired: dict) -> str:
    """Δ at-fault scene by scene (episodes of one short recording share its crowd) and the sign test over scenes."""
    pairs = [p for p in paired["pairs"] if p.get("by_scene")]
    if not pairs:
        return ""
    scenes = sorted({s for p in pairs for s in p["by_scene"]["scenes"]})
    ref = paired["reference"]
    head = ["scene", "start windows"] + [f"{p['forecaster']} − {ref}: Δ at-fault (b/c, n)" for p in pairs]
    lines = ["#### Scene by scene", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for sc in scenes:
        cells = [sc, str(max(p["by_scene"]["scenes"].get(sc, {}).get("start_windows", 0) for p in pairs))]
        for p in pairs:
            v = p["by_scene"]["scenes"].get(sc)
            cells.append(f"{v['diff']:+.3f} ({v['discordant'][0]}/{v['discordant'][1]}, {v['n']})" if v else "–")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Sign test over scenes (exact binomial, scenes with Δ ≠ 0): " + "; ".join(
        f"{p['forecaster']}: lower in {p['by_scene']['lower']}, higher in {p['by_scene']['higher']} "
        f"(p {_p(p['by_scene']['sign_p'])})" for p in pairs) + ". Start windows: distinct start times placed on the "
        "scene; where they are few, its episodes share one crowd and count as one situation more than as many."]
    return "\n".join(lines)


def encounter_markdown(summary: dict) -> str:
    enc = summary.get("encounters") or {}
    if not enc.get("episodes"):
        return "### Encounters\n\nNo ok episode."
    lines = ["### Encounters", "",
             f"Rule: {enc['rule']}. {enc['share_with_encounter']:.1%} of {enc['episodes']} ok episodes have at least "
             f"one encounter ({enc['encounters_per_episode']:.2f} per episode)."]
    place = summary.get("placement")
    if place:
        lines.append(f"Placement: {place['placed']} episodes placed, {place['skipped_slots']} slots skipped "
                     "(one warning line each when the run started).")
    for title, key in (("encounter type", "by_type"), ("agent class", "by_class")):
        lines += ["", f"By {title}, all forecasters pooled (an episode counts under each type/class it meets):", ""]
        head = [title, "episodes"] + [METRICS[n].title for n in BREAKDOWN_COLUMNS]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for g, ms in enc[key].items():
            cells = [g, str(ms["at_fault"]["n"])] + [_ci(ms[n], METRICS[n].fmt) for n in BREAKDOWN_COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
        fcs = enc.get("by_forecaster", {})
        groups = list(enc[key])
        lines += ["", f"At-fault rate by {title} and forecaster (n episodes):", ""]
        lines += ["| forecaster | " + " | ".join(groups) + " |", "|" + "---|" * (len(groups) + 1)]
        for fc, b in fcs.items():
            cells = [(_ci(b[key][g]["at_fault"], "{:.3f}") + f" ({b[key][g]['at_fault']['n']})") if g in b[key] else "–"
                     for g in groups]
            lines.append(f"| {fc} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ci(a: dict, fmt: str) -> str:
    if not a["n"] or not math.isfinite(a["mean"]):
        return "–"
    return f"{fmt.format(a['mean'])} [{fmt.format(a['lo'])}, {fmt.format(a['hi'])}]"


def write_paired_csv(path: Path, paired: dict) -> None:
    """One row per (forecaster, metric): diff, CI, p, Holm p, discordant counts."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["forecaster", "reference", "n", "metric", "kind", "diff", "lo", "hi", "p", "p_holm", "b", "c",
                    "mdd_at_fault", "separated"])
        for p in paired.get("pairs", []):
            for name, m in p["metrics"].items():
                b, c = m["discordant"] or (None, None)
                w.writerow([p["forecaster"], p["reference"], p["n"], name, m["kind"], m["diff"], m["lo"], m["hi"], m["p"],
                            m["p_holm"], b, c, p["mdd_at_fault"], p["separated"]])


def plot_paired(run_dir: Path, summary: dict) -> None:
    """paired_differences.png: Δ vs the reference with 95% paired CIs, one panel per rate and safety metric."""
    pairs = (summary.get("paired") or {}).get("pairs") or []
    if not pairs:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ("success", "collision", "at_fault", "min_distance_m", "min_ttc_s", "intrusion_time")
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.6), sharey=True)
    fcs = [p["forecaster"] for p in pairs]
    for ax, name in zip(axes, names):
        for y, p in enumerate(pairs):
            m = p["metrics"][name]
            lo, hi = (m["lo"], m["hi"]) if math.isfinite(m["lo"]) else (m["diff"], m["diff"])
            ax.errorbar(m["diff"], y, xerr=[[m["diff"] - lo], [hi - m["diff"]]], fmt="o", capsize=4,
                        color="tab:red" if m.get("p_holm") is not None and m["p_holm"] < 0.05 else "tab:blue")
        ax.axvline(0.0, color="grey", lw=1)
        ax.set_title(f"Δ {METRICS[name].title}")
        ax.set_yticks(range(len(fcs)), fcs)
    fig.suptitle(f"paired differences vs {summary['paired']['reference']} (95% paired bootstrap CI; red: Holm p < 0.05)")
    fig.tight_layout()
    fig.savefig(run_dir / "paired_differences.png", dpi=90)
    plt.close(fig)


BREAKDOWN_METRICS = ("success", "collision", "at_fault", "min_distance_m", "min_ttc_s", "intrusion_time")
NO_ENCOUNTER = "none"


def encounter_summary(records: list[EpisodeRecord], cache: dict[str, dict[str, float]] | None = None) -> dict:
    """The summary.json ``encounters`` block: the share of ok episodes with ≥ 1 encounter, and the safety
    metrics (mean, 95 % bootstrap CI, n) over the episodes with ≥ 1 encounter of each type / agent class
    (an episode may count under several; ``none``: episodes without an encounter), pooled over forecasters
    and per forecaster (``by_forecaster``). ``cache``: key -> episode_metrics, to compute each once."""
    rows = []
    for r in records:
        if r.ok:
            enc = encounters(r)
            m = cache[r.key] if cache is not None and r.key in cache else episode_metrics(r)
            rows.append((r.meta.get("forecaster", "?"), {e.type for e in enc} or {NO_ENCOUNTER},
                         {e.agent_class for e in enc} or {NO_ENCOUNTER}, {k: m[k] for k in BREAKDOWN_METRICS}, len(enc)))

    def groups(sel: list, which: int) -> dict:
        names = sorted({g for row in sel for g in row[which]}, key=lambda g: (g == NO_ENCOUNTER, g))
        out = {}
        for g in names:
            vals = [row[3] for row in sel if g in row[which]]
            out[g] = {k: vars(bootstrap_ci(np.array([v[k] for v in vals], float))) for k in BREAKDOWN_METRICS}
        return out

    def block(sel: list) -> dict:
        n = len(sel)
        return {"share_with_encounter": (sum(row[4] > 0 for row in sel) / n) if n else float("nan"), "episodes": n,
                "encounters_per_episode": (sum(row[4] for row in sel) / n) if n else float("nan"),
                "by_type": groups(sel, 1), "by_class": groups(sel, 2)}

    out = block(rows)
    out["rule"] = (f"nominal straight start-goal path at {CRUISE_SPEED_MPS} m/s passes within {ENCOUNTER_DISTANCE_M} m "
                   f"(surface distance) of a recorded agent at the same time")
    out["by_forecaster"] = {fc: block([row for row in rows if row[0] == fc]) for fc in sorted({row[0] for row in rows})}
    return out
