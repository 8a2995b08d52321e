"""`forecaster eval` with a model that fails (issue 17): the others' results are printed and written, the
failed one is reported with its reason, the exit code is 1, and a traceback appears only with --debug.

The bad models are plug-ins in a tmp module put on PYTHONPATH, as a user's own package would be; the
samples are one window in a synthetic data root (a scale and an empty scene folder: no SDD needed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BAD_MODULE = '''
import numpy as np
from forecaster.api import Prediction, SceneFreeForecaster


class NaNForecaster(SceneFreeForecaster):
    name = "nan"

    def predict(self, history, scene):
        return Prediction(np.full((len(history), 1, 12, 2), np.nan), np.ones((len(history), 1)))


class WrongShape(SceneFreeForecaster):
    name = "wrong-shape"

    def predict(self, history, scene):
        return Prediction(np.zeros((len(history), 1, 5, 2)), np.ones((len(history), 1)))


class BrokenInit:
    def __init__(self):
        raise RuntimeError("weights file missing")
'''


@pytest.fixture
def setup(tmp_path) -> tuple[Path, Path, dict]:
    """(data root, csv, environment with the bad module importable)."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "badpkg.py").write_text(BAD_MODULE)
    root = tmp_path / "sdd"
    (root / "scales").mkdir(parents=True)
    (root / "scales" / "estimated_scales.yaml").write_text("quad:\n  video0:\n    scale: 0.05\n")
    (root / "scenes" / "quad_0").mkdir(parents=True)
    csv_path = tmp_path / "one.csv"
    csv_path.write_text("metaId,sceneId,trackId,frame,x,y\n" + "".join(f"3,quad_0,9,{12 * i},{100 + 5 * i},200\n" for i in range(20)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(tmp_path / "pkg")]), "OMP_NUM_THREADS": "1"}
    return root, csv_path, env


def _eval(setup, *extra: str) -> subprocess.CompletedProcess:
    root, csv_path, env = setup
    cmd = [sys.executable, "-m", "forecaster.cli", "eval", "--csv", str(csv_path), "--data", str(root), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=120)


def test_eval_keeps_every_finished_model_when_others_fail(setup, tmp_path):
    out = tmp_path / "r.json"
    p = _eval(setup, "--model", "cv", "badpkg:NaNForecaster", "static", "badpkg:WrongShape", "badpkg:BrokenInit",
              "--json", str(out))
    assert p.returncode == 1, p.stderr
    assert [r["model"] for r in json.loads(out.read_text())] == ["cv", "static"]
    table = p.stdout.splitlines()
    assert any(line.startswith("cv ") for line in table) and any(line.startswith("static ") for line in table)
    assert "Traceback" not in p.stderr
    assert "model 'badpkg:NaNForecaster' failed: ForecasterError: forecaster 'nan': trajectories contain NaN" in p.stderr
    assert "model 'badpkg:WrongShape' failed: ForecasterError: forecaster 'wrong-shape': trajectories have shape (1, 1, 5, 2)" in p.stderr
    assert "model 'badpkg:BrokenInit' failed: RuntimeError: weights file missing" in p.stderr
    assert "3 of 5 model(s) failed" in p.stderr


def test_eval_debug_shows_the_traceback(setup):
    p = _eval(setup, "--model", "badpkg:NaNForecaster", "cv", "--debug")
    assert p.returncode == 1
    assert "Traceback (most recent call last)" in p.stderr and "validate_prediction" in p.stderr
    assert "cv " in p.stdout


def test_eval_user_error_is_one_line_and_debug_adds_the_traceback(setup):
    p = _eval(setup, "--model", "cv", "--split", "test")  # --csv and --split together: argparse's own error
    assert p.returncode == 2 and "not allowed with argument" in p.stderr
    root, csv_path, env = setup
    bad = csv_path.with_name("bad.csv")
    bad.write_text("metaId,sceneId,trackId,frame,x,y\n3,quad_0,9,0,abc,200\n")
    for debug in ((), ("--debug",)):
        p = subprocess.run([sys.executable, "-m", "forecaster.cli", "eval", "--model", "cv", "--csv", str(bad), "--data", str(root),
                            *debug], capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
        assert p.returncode == 2 and f"{bad}: line 2: non-numeric field" in p.stderr
        assert ("Traceback" in p.stderr) == bool(debug)
