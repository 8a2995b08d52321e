"""`forecaster eval` end to end: table, JSON, saved predictions that recompute to the same figures."""

import json

import numpy as np
import pytest

from forecaster.cli import main
from forecaster.data import load_split
from forecaster.metrics import summarize

pytestmark = pytest.mark.sdd


def test_eval_test_split_saves_recomputable_predictions(sdd_root, tmp_path, capsys):
    out_json, out_npz = tmp_path / "r.json", tmp_path / "p.npz"
    assert main(["eval", "--model", "cv-noise", "--split", "test", "--k", "20", "--data", str(sdd_root),
                 "--json", str(out_json), "--save-predictions", str(out_npz)]) == 0
    assert "cv-noise" in capsys.readouterr().out
    res = json.loads(out_json.read_text())[0]
    assert res["samples"] == 2829 and res["k"] == 20
    z = np.load(out_npz)
    assert z["trajectories"].shape == (2829, 20, 12, 2)
    test = load_split("test", sdd_root)
    np.testing.assert_array_equal(z["metaId"], test.meta_id)
    again = summarize(z["trajectories"], test.future_px)
    assert again.min_ade == pytest.approx(res["min_ade_px"]) and again.min_fde == pytest.approx(res["min_fde_px"])
    # the strongest simple baseline already beats the seed paper's table (15.73 / 28.18 px)
    assert res["min_ade_px"] < 15.73 and res["min_fde_px"] < 28.18
    assert 0.0 <= res["offroad_rate"] <= 1.0


def test_eval_any_csv(sdd_root, tmp_path, capsys):
    p = tmp_path / "mine.csv"
    p.write_text("metaId,sceneId,trackId,frame,x,y\n" + "".join(f"3,quad_1,9,{12 * i},{100 + 5 * i},200\n" for i in range(20)))
    out = tmp_path / "r.json"
    assert main(["eval", "--model", "cv", "--csv", str(p), "--data", str(sdd_root), "--json", str(out)]) == 0
    res = json.loads(out.read_text())[0]
    assert res["samples"] == 1 and res["min_ade_px"] == pytest.approx(0.0, abs=1e-9)


def test_eval_errors_are_one_line(sdd_root, capsys):
    assert main(["eval", "--model", "nope", "--data", str(sdd_root)]) == 2
    assert "unknown forecaster 'nope'" in capsys.readouterr().err
