"""The report is rebuilt from the run folder alone: table, CSV, plots, and a metric (min TTC) computed
from the recorded agents with no simulation."""

from __future__ import annotations

import csv
import json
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
