"""``index.html``: the run report people open, a static page (no server, opens from disk).

It shows what the run is (provenance), the side-by-side table (open-loop beside closed-loop), the
paired comparison and encounter breakdowns when summary.json has them, the plots, an episode
browser (every episode a row, worst first, filterable by outcome, forecaster and scene) and
browser-playable videos of the episodes that matter, side by side per situation.

The page is a Jinja2 template (``templates/index.html.j2``); plots are static PNGs (matplotlib,
the same figures as the markdown report): no JavaScript library to ship or fetch, nothing that
needs the network, and a 1000-episode page stays a few hundred kB (thumbnails load lazily).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from testbed.runs import report_media as media
from testbed.runs.metrics import Aggregate
from testbed.runs.provenance import describe
from testbed.runs.record import EpisodeRecord
from testbed.runs.report import TABLE_METRICS, _ci, _fmt, trajnet_label, trajnet_missing
from testbed.runs.results import read_records

INDEX_FILE = "index.html"


def _num(x) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def side_by_side(summary: dict) -> dict:
    """Header and rows of the side-by-side table; each cell is (text, sort value)."""
    head = ["forecaster", "episodes ok/failed", f"{trajnet_label(summary)} minADE / minFDE px", "episode minADE / minFDE m"]
    head += [m.title for m in TABLE_METRICS]
    rows = []
    for fc, row in summary["rows"].items():
        m = {k: Aggregate(**v) for k, v in row["metrics"].items()}
        tj = row.get("trajnet_test")
        ep_ade, ep_fde = m["episode_min_ade_m"].mean, m["episode_min_fde_m"].mean
        cells = [(fc, fc), (f"{row['ok']}/{row['failed']}", row["ok"]),
                 ((f"{tj['min_ade_px']:.2f} / {tj['min_fde_px']:.2f} (K={tj['k']})", tj["min_ade_px"]) if tj
                  else (trajnet_missing(row), None)),
                 (f"{_fmt(ep_ade, '{:.2f}')} / {_fmt(ep_fde, '{:.2f}')}", _num(ep_ade))]
        for spec in TABLE_METRICS:
            a = m[spec.name]
            cells.append((_ci(a, spec.fmt) if spec.ci else _fmt(a.mean, spec.fmt), _num(a.mean)))
        rows.append(cells)
    return {"head": head, "rows": rows, "open_loop_columns": 4}


def paired_table(summary: dict) -> dict | None:
    """The paired comparison (issue 12's ``summary['paired']``) as a table, or None when absent."""
    paired = summary.get("paired")
    if not paired or not paired.get("pairs"):
        return None
    names = []
    for p in paired["pairs"]:
        names += [k for k in p.get("metrics", {}) if k not in names]
    head = ["forecaster", "vs", "n", "separated", "MDD at-fault"] + [f"Δ {n}" for n in names]
    rows = []
    for p in paired["pairs"]:
        cells = [(p.get("forecaster"), p.get("forecaster")), (p.get("reference"), p.get("reference")), (p.get("n"), p.get("n")),
                 ("yes" if p.get("separated") else "no", int(bool(p.get("separated")))),
                 (_fmt(p.get("mdd_at_fault"), "{:.3f}"), _num(p.get("mdd_at_fault")))]
        for n in names:
            d = p.get("metrics", {}).get(n)
            if not d:
                cells.append(("–", None))
                continue
            text = f"{_fmt(d.get('diff'), '{:+.3f}')} [{_fmt(d.get('lo'), '{:+.3f}')}, {_fmt(d.get('hi'), '{:+.3f}')}]"
            p_adj = d.get("p_holm", d.get("p"))
            text += f" p={_fmt(p_adj, '{:.3g}')}" if p_adj is not None else ""
            if d.get("discordant"):
                text += f" ({d['discordant'][0]}/{d['discordant'][1]})"
            cells.append((text, _num(d.get("diff"))))
        rows.append(cells)
    verdicts = [p["verdict"] for p in paired["pairs"] if p.get("verdict")]
    return {"head": head, "rows": rows, "reference": paired.get("reference"), "verdicts": verdicts}


def encounter_tables(summary: dict) -> list[dict]:
    """Issue 12's ``summary['encounters']`` breakdowns (by encounter type, by agent class) as tables."""
    enc = summary.get("encounters")
    if not isinstance(enc, dict):
        return []
    sections = {"": enc} if "by_type" in enc or "by_class" in enc else {k: v for k, v in enc.items() if isinstance(v, dict)}
    out = []
    for label, sec in sections.items():
        for part, title in (("by_type", "by encounter type"), ("by_class", "by agent class")):
            groups = sec.get(part) or {}
            metrics = sorted({m for g in groups.values() for m in g})
            rows = [[(g, g)] + [(_cell(groups[g].get(m)), _num((groups[g].get(m) or {}).get("mean"))) for m in metrics]
                    for g in groups]
            if rows:
                out.append({"title": f"{label + ': ' if label else ''}{title}", "head": [part[3:]] + metrics, "rows": rows,
                            "share": sec.get("share_with_encounter"), "episodes": sec.get("episodes")})
    return out


def _cell(d: dict | None) -> str:
    if not d:
        return "–"
    return f"{_fmt(d.get('mean'), '{:.3f}')} [{_fmt(d.get('lo'), '{:.3f}')}, {_fmt(d.get('hi'), '{:.3f}')}] n={d.get('n', '?')}"


def figures(run_dir: Path, summary: dict) -> tuple[list[dict], list[str]]:
    """The plots that have something to show, and one line for each left out saying why."""
    shown, left_out = [], []
    if (run_dir / "metrics_by_forecaster.png").is_file():
        shown.append({"src": "metrics_by_forecaster.png", "title": "closed-loop metrics by forecaster (mean, 95% bootstrap CI)"})
    with_tj = [fc for fc, r in summary["rows"].items() if r.get("trajnet_test")]
    if len(with_tj) >= 3 and (run_dir / "openloop_vs_atfault.png").is_file():
        shown.append({"src": "openloop_vs_atfault.png",
                      "title": f"open-loop accuracy (TrajNet {summary.get('trajnet_split', 'test')} minADE) vs at-fault rate"})
    else:
        left_out.append(f"open-loop vs at-fault plot left out: TrajNet test scores for {len(with_tj)} forecaster(s) "
                        f"({', '.join(with_tj) or 'none'}); a rank correlation needs at least 3 (no TrajNet data, "
                        "or forecasters without a TrajNet evaluation).")
    if not summary.get("encounters"):
        left_out.append("per-encounter and per-class breakdowns left out: summary.json has no 'encounters' section.")
    return shown, left_out


def episode_rows(records: list[EpisodeRecord]) -> list[dict]:
    """Every episode as a row of the episode browser, worst first."""
    rows = []
    for r in sorted(records, key=media.severity):
        d = media.metric_value("min_distance_m", r)
        av = media.metric_value("avoidable_at_fault", r)
        seen = media.metric_value("foreseen_at_fault", r)
        fault = media.metric_value("at_fault", r)
        outcome = media.outcome(r)
        if outcome == "timeout":  # the timeout forensics' verdict instead (testbed/runs/arrival.py)
            late = media.metric_value("avoidable_timeout", r)
            av, seen = (None if late is None or not math.isfinite(late) else late), None
        rows.append({"key": r.key, "situation": media.situation(r), "scene": r.meta.get("scene_id", "?"),
                     "forecaster": r.meta.get("forecaster", "?"), "controller": r.meta.get("controller", "?"),
                     "seed": r.meta.get("seed"), "outcome": outcome, "reason": r.reason,
                     "min_distance": _fmt(d, "{:.2f}"), "min_distance_sort": _num(d),
                     "at_fault": "–" if fault is None else ("yes" if fault else "no"),
                     "avoidable": "–" if av is None else ("no" if not av else ("yes, foreseen" if seen else "yes")),
                     "contacts": len(r.contacts), "thumb": None, "video": None})
    return rows


def build_media(run_dir: Path, records: list[EpisodeRecord], rows: list[dict], data, videos: int, codec: str) -> tuple[list[dict], int]:
    """Render (or reuse) videos of the selected groups and thumbnails of every episode; fill the rows' links."""
    cache = media.MediaCache(run_dir, data, codec)
    by_key = {row["key"]: row for row in rows}
    groups = []
    for i, group in enumerate(media.select_videos(records, videos)):
        items = []
        for r in group:
            src = cache.video(r).relative_to(run_dir).as_posix()
            by_key[r.key]["video"] = f"#group{i}"
            items.append({"forecaster": r.meta.get("forecaster", "?"), "src": src, "outcome": media.outcome(r),
                          "min_distance": by_key[r.key]["min_distance"]})
        groups.append({"id": f"group{i}", "situation": media.situation(group[0]), "scene": group[0].meta.get("scene_id"),
                       "videos": items})
    for r in records:
        if r.ok and r.arrays_file and len(r.robot) > 1:
            by_key[r.key]["thumb"] = cache.thumbnail(r).relative_to(run_dir).as_posix()
    return groups, cache.rendered


def write_html_report(run_dir: str | Path, summary: dict | None = None, data: str | Path | None = None,
                      videos: int = 5, codec: str = "h264") -> Path:
    """Write ``run_dir/index.html`` (and its videos/thumbnails, cached) from the run folder; returns its path.
    ``summary``: the run's summary (default: read summary.json); ``videos``: worst episodes per forecaster
    with a video (0: thumbnails only); ``codec``: h264 (MP4) or vp9 (WebM)."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    run_dir = Path(run_dir)
    if summary is None:
        path = run_dir / "summary.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path} is missing: run `testbed report {run_dir}` to write the summary first")
        summary = json.loads(path.read_text())
    records = read_records(run_dir)
    rows = episode_rows(records)
    groups, rendered = build_media(run_dir, records, rows, data, videos, codec)
    shown, left_out = figures(run_dir, summary)
    env = Environment(loader=PackageLoader("testbed.runs", "templates"), autoescape=select_autoescape(["html", "j2"]))
    page = env.get_template("index.html.j2").render(
        title=f"loopcast run report: {run_dir.resolve().name}", about=describe(run_dir, summary, data), summary=summary,
        table=side_by_side(summary), paired=paired_table(summary), encounters=encounter_tables(summary),
        figures=shown, left_out=left_out, episodes=rows, groups=groups, videos_per_forecaster=videos,
        filters={k: sorted({r[k] for r in rows}, key=str) for k in ("forecaster", "scene")},
        outcomes=[o for o in media.OUTCOMES if any(r["outcome"] == o for r in rows)],
        has_avoidable="avoidable_at_fault" in media.METRICS, codec=codec,
        failures={fc: r["failure_examples"] for fc, r in summary["rows"].items() if r.get("failed")})
    out = run_dir / INDEX_FILE
    tmp = out.with_suffix(".part.html")
    tmp.write_text(page)
    tmp.replace(out)
    return out
