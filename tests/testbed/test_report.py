"""The report is rebuilt from the run folder alone: table, CSV, plots, and a metric (min TTC) computed
from the recorded agents with no simulation."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from testbed.cli import RunOptions, main, run_sweep_files
from testbed.runs.metrics import TTC_CAP_S, min_ttc, time_to_collision
from testbed.runs.results import read_records

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "circle_crossing.py"


def test_time_to_collision_analytic():
    p = np.array([[5.0, 0.0], [0.5, 0.0], [5.0, 0.0], [0.0, 3.0]])
    v = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    ttc = time_to_collision(p, v, np.array([1.0, 1.0, 1.0, 1.0]))
    assert ttc[0] == pytest.approx(4.0)  # closes 5 m at 1 m/s until the discs touch at 1 m
    assert ttc[1] == 0.0  # already overlapping
    assert np.isinf(ttc[2]) and np.isinf(ttc[3])  # moving apart / passing 3 m away


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    run_sweep_files([str(SCENARIO)], RunOptions(forecasters=("static", "cv"), episodes=2, out=str(out), progress=False,
                                                print_table=False))
    return out


def test_report_writes_table_csv_and_plots(small_run):
    md = (small_run / "summary.md").read_text().splitlines()
    start = next(i for i, line in enumerate(md) if line.startswith("| forecaster"))  # after the provenance header
    marginal = md[start: md.index("", start)]  # the side-by-side table; the paired and encounter parts follow
    rows = [line for line in marginal if line.startswith("| static") or line.startswith("| cv")]
    assert len(rows) == 2
    assert "Paired comparison against `cv`" in "\n".join(md) and "Spearman" not in "\n".join(md)
    assert "min TTC s" in next(line for line in md if line.startswith("| forecaster"))  # after the provenance header
    with open(small_run / "summary.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [r["forecaster"] for r in table] == ["static", "cv"] and "min_ttc_s" in table[0]
    for png in ("metrics_by_forecaster.png", "openloop_vs_atfault.png"):
        assert (small_run / png).stat().st_size > 1000
    summary = json.loads((small_run / "summary.json").read_text())
    assert summary["identical_episodes"] is True
    assert all(v["checkpoint"] for v in summary["forecasters"].values())


def test_report_recomputes_ttc_from_the_record_without_simulating(small_run, monkeypatch):
    import testbed.world.sources as sources

    def no_sim(*a, **k):
        raise AssertionError("the report must not simulate")

    monkeypatch.setattr(sources, "make_world", no_sim)
    assert main(["report", str(small_run), "--no-trajnet"]) == 0
    recs = [r for r in read_records(small_run) if r.ok]
    assert recs and all(r.arrays_file for r in recs)
    by_hand = []
    for r in recs:
        with np.load(small_run / r.arrays_file) as z:
            xy, radius = z["agent_xy"].astype(float), z["agent_radius_m"].astype(float)
        robot = r.robot_array()
        best = TTC_CAP_S
        for t in range(1, len(robot)):
            heading = np.array([np.cos(robot[t, 2]), np.sin(robot[t, 2])])
            for j in range(xy.shape[1]):
                if np.isfinite(xy[t, j]).all() and np.isfinite(xy[t - 1, j]).all():
                    v = (xy[t, j] - xy[t - 1, j]) / r.dt_s - robot[t, 3] * heading
                    tau = time_to_collision((xy[t, j] - robot[t, :2])[None], v[None], np.array([radius[j] + r.robot_radius_m]))
                    best = min(best, float(tau[0]))
        by_hand.append(best)
        assert min_ttc(r) == pytest.approx(best, abs=1e-6)
    summary = json.loads((small_run / "summary.json").read_text())
    assert summary["rows"]["cv"]["metrics"]["min_ttc_s"]["n"] == 2


def test_every_record_names_its_forecaster_checkpoint(small_run):
    assert all(r.meta["forecaster_checkpoint"] for r in read_records(small_run))


@pytest.fixture(scope="module")
def run_with_nan_forecaster(small_run, tmp_path_factory, sdd_root) -> Path:
    """small_run (static, cv) plus a NaN-returning plug-in forecaster's episodes, with TrajNet data present
    ($LOOPCAST_SDD, which ``sdd_root`` requires): the plug-in's episodes fail, and so does its TrajNet evaluation
    (issue 17)."""
    import shutil

    out = tmp_path_factory.mktemp("nanrun") / "run"
    shutil.copytree(small_run, out)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LOOPCAST_CACHE", str(tmp_path_factory.mktemp("cache")))
        run_sweep_files([str(SCENARIO)], RunOptions(forecasters=("static", "cv", "testbed.models_for_tests:NaNForecaster"),
                                                    episodes=2, out=str(out), progress=False, print_table=False))
    return out


def test_report_survives_a_forecaster_whose_trajnet_evaluation_fails(run_with_nan_forecaster, sdd_root, tmp_path, monkeypatch):
    run = run_with_nan_forecaster
    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path / "cache"))
    for f in ("summary.md", "summary.csv", "summary.json", "index.html"):
        (run / f).unlink(missing_ok=True)
    assert main(["report", str(run), "--data", str(sdd_root), "--html"]) == 0
    nan = "testbed.models_for_tests:NaNForecaster"
    summary = json.loads((run / "summary.json").read_text())
    rows = summary["rows"]
    assert rows[nan]["trajnet_test"] is None and "trajectories contain NaN" in rows[nan]["trajnet_test_error"]
    for fc in ("static", "cv"):
        assert rows[fc]["trajnet_test"]["min_ade_px"] > 0 and rows[fc]["trajnet_test_error"] is None
    md = (run / "summary.md").read_text()
    nan_row = next(line for line in md.splitlines() if line.startswith(f"| {nan}"))
    assert "– (ForecasterError: forecaster 'nan': trajectories contain NaN" in nan_row
    assert "evaluated now" in md and str(tmp_path / "cache") in md
    with open(run / "summary.csv") as fh:
        table = {r["forecaster"]: r for r in csv.DictReader(fh)}
    assert float(table["cv"]["trajnet_min_ade_px"]) > 0 and "NaN" in table[nan]["trajnet_error"]
    html = (run / "index.html").read_text()
    assert "trajectories contain NaN" in html and (run / "metrics_by_forecaster.png").is_file()
    # the second report reads the cache and says so (with the file), the failed row is evaluated again
    assert main(["report", str(run), "--data", str(sdd_root)]) == 0
    md = (run / "summary.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("TrajNet test figures"))
    assert "cache" in line and str(tmp_path / "cache") in line and "evaluated now" not in line


def test_trajnet_cache_key_follows_the_data_root(small_run, sdd_root, tmp_path, monkeypatch):
    """The same forecaster on another data root (a different file list) is not served from the first's cache."""
    from testbed.runs.openloop import trajnet_test_table

    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path / "cache"))
    other = tmp_path / "sdd"
    other.mkdir()
    for d in sdd_root.iterdir():
        (other / d.name).symlink_to(d)
    (other / "EXTRA.txt").write_text("a new file changes the data root's digest\n")
    first = trajnet_test_table(["cv"], sdd_root)
    again = trajnet_test_table(["cv"], sdd_root)
    moved = trajnet_test_table(["cv"], other)
    assert "evaluated now" in first.origin["cv"] and again.origin["cv"].startswith("cache")
    assert "evaluated now" in moved.origin["cv"]
    assert first.scores["cv"]["data_digest"] != moved.scores["cv"]["data_digest"]
    assert first.scores["cv"]["min_ade_px"] == pytest.approx(moved.scores["cv"]["min_ade_px"])
    assert len(list((tmp_path / "cache").rglob("*.json"))) == 2
    monkeypatch.delenv("LOOPCAST_SDD")
    none = trajnet_test_table(["cv"], None)
    assert none.scores == {} and "none (no SDD data root" in none.line


def test_trajnet_figures_of_another_checkpoint_are_not_shown(sdd_root, tmp_path, monkeypatch):
    """The run's episodes recorded one checkpoint, the forecaster now loads another: a reason, not figures."""
    from testbed.runs.openloop import trajnet_test_table

    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path / "cache"))
    t = trajnet_test_table(["static", "cv"], sdd_root, {"static": None, "cv": "0123456789abcdef"})
    assert "cv" not in t.scores and "the run's episodes used 0123456789abcdef" in t.errors["cv"]
    assert t.scores["static"]["k"] == 1 and t.origin["cv"] == "failed" and "failed (reason in its row): cv" in t.line


def test_the_open_loop_column_can_show_the_validation_split_instead_of_test(small_run, sdd_root, tmp_path, monkeypatch):
    """``--trajnet-split val`` scores the validation videos (what `forecaster eval --split val` scores), caches them
    apart from the test figures and labels the column, so iterating with the testbed never shows test figures."""
    from forecaster.data import load_split
    from forecaster.evaluate import evaluate
    from forecaster.registry import load_forecaster
    from testbed.runs.openloop import trajnet_test_table

    monkeypatch.setenv("LOOPCAST_CACHE", str(tmp_path / "cache"))
    val = trajnet_test_table(["cv"], sdd_root, split="val")
    test = trajnet_test_table(["cv"], sdd_root)
    expected = evaluate(load_forecaster("cv"), load_split("val", sdd_root), sdd_root)[0]
    assert val.scores["cv"]["samples"] == expected.samples < test.scores["cv"]["samples"]
    assert val.scores["cv"]["min_ade_px"] == pytest.approx(expected.min_ade_px)
    assert val.scores["cv"]["min_ade_px"] != pytest.approx(test.scores["cv"]["min_ade_px"])
    assert val.line.startswith("TrajNet val figures") and len(list((tmp_path / "cache").rglob("*.json"))) == 2
    run = tmp_path / "run"
    shutil.copytree(small_run, run)  # the module's run keeps its test-split report
    assert main(["report", str(run), "--data", str(sdd_root), "--trajnet-split", "val"]) == 0
    md = (run / "summary.md").read_text()
    assert "| TrajNet val minADE/minFDE px |" in md and "TrajNet val figures" in md
    with pytest.raises(ValueError, match="one of"):
        trajnet_test_table(["cv"], sdd_root, split="train")
