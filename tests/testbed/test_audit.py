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


def test_audit_lists_every_timeout_and_whether_the_line_robot_arrives(tmp_path, capsys):
    from dataclasses import replace

    from testbed.models_for_tests import StandStill
    from testbed.runs.cases import Case, _scenario, case_record, plaza_scene
    from testbed.runs.results import append_record

    def parked_on(name, truth):
        case = Case(name, plaza_scene(), _scenario((2.0, 10.0, 0.0), (18.0, 10.0)), truth, prediction="cv", duration_s=20.0)
        rec = case_record(case, StandStill())
        return replace(rec, key=name, meta={**rec.meta, "forecaster": "cv", "scenario": {**rec.meta["scenario"], "name": name}})

    append_record(tmp_path, parked_on("open_line", []))
    append_record(tmp_path, parked_on("blocked_line", [lambda t: np.array([10.0, 10.0])]))  # stands on it for good
    from testbed.runs.audit import audit_timeouts

    out = audit_timeouts(tmp_path, "cv")
    assert out["episodes"] == 2 and out["timeouts"] == 2 and out["avoidable_timeouts"] == 1
    by_name = {a["episode"]: a for a in out["timeouts_list"]}
    assert by_name["open_line"]["avoidable"] and 13.0 < by_name["open_line"]["line_arrival_s"] < 14.0
    assert not by_name["blocked_line"]["avoidable"] and by_name["blocked_line"]["line_arrival_s"] is None
    assert by_name["open_line"]["end_distance_m"] == 16.0 and by_name["open_line"]["freeze_s"] > 19.0
    assert main(["audit", str(tmp_path), "--forecaster", "cv", "--timeouts"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert len(lines) == 3 and lines[-1]["avoidable_timeouts"] == 1
