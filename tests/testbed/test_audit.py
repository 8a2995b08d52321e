"""``testbed audit``: the sub-sample excursion by hand, and the audit of a real run's at-fault contacts."""

from __future__ import annotations

import json

import numpy as np

from testbed.cli import main
from testbed.runs.audit import audit_run, sub_sample_excursion
from testbed.runs.metrics import at_fault
from testbed.runs.results import read_records


def test_sub_sample_excursion_is_the_distance_from_the_line_between_samples():
    xy = np.c_[np.arange(9.0), np.zeros(9)]  # walking along x at one unit per step
    assert sub_sample_excursion(xy, 2, 4) == 0.0  # on the line between samples 0 and 4
    xy[6, 1] = 0.7  # a box that jumps 0.7 off the line between samples 4 and 8, and back
    assert np.isclose(sub_sample_excursion(xy, 6, 4), 0.7)
    xy[8] = np.nan
    assert np.isnan(sub_sample_excursion(xy, 6, 4))  # the next sample is not recorded


def test_audit_lists_every_at_fault_episode_of_a_run(tmp_path, capsys):
    from pathlib import Path

    circle = Path(__file__).resolve().parents[2] / "scenarios" / "circle_crossing.py"
    assert main(["run", str(circle), "--episodes", "12", "--forecaster", "static", "--out", str(tmp_path),
                 "--no-progress", "--no-html", "--workers", "1"]) == 0
    capsys.readouterr()
    faults = sum(at_fault(r) > 0 for r in read_records(tmp_path))
    out = audit_run(tmp_path, "static")
    assert out["episodes"] == 12 and out["at_fault_episodes"] == faults > 0
    assert all(c["agent_class"] == "Pedestrian" and isinstance(c["avoidable"], bool) for c in out["contacts"])
    assert main(["audit", str(tmp_path), "--forecaster", "static"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert json.loads(lines[-1])["at_fault_episodes"] == faults and len(lines) == len(out["contacts"]) + 1
    assert main(["audit", str(tmp_path), "--forecaster", "p2t"]) == 2  # no such episodes: one clear error
