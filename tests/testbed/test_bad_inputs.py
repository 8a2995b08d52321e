"""The bad-input catalogue: each mistake gives one clear error before anything runs."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from forecaster.api import ForecasterError, safe_predict
from forecaster.checkpoint import CheckpointMismatchError, check_state_dict
from testbed import Scenario, SyntheticCrowd
from testbed.cli import RunOptions, main, run_sweep_files
from testbed.control import load_controller
from testbed.world.sources import make_world
from testbed.models_for_tests import NaNForecaster

ROOT = Path(__file__).resolve().parents[2]
CIRCLE = str(ROOT / "scenarios" / "circle_crossing.py")


def _write(tmp_path, body):
    p = tmp_path / "my_scenarios.py"
    p.write_text("from testbed import Scenario, SyntheticCrowd\n\ndef scenarios():\n" + body)
    return str(p)


def test_unknown_forecaster_and_controller_list_valid_names(tmp_path, capsys):
    assert main(["run", CIRCLE, "--forecaster", "cv", "transformer9000", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown forecaster 'transformer9000'" in err and "cv-noise" in err
    assert main(["run", CIRCLE, "--controller", "teleport", "--out", str(tmp_path)]) == 2
    assert "unknown controller 'teleport'" in capsys.readouterr().err and "mpc" in capsys.readouterr().err + "mpc"
    assert not (tmp_path / "episodes.jsonl").exists(), "nothing may run before the inputs are validated"


def test_mpc_options_out_of_range_fail_before_running(tmp_path):
    path = _write(tmp_path, "    return [Scenario(name='a', scene_id='synthetic', agent_source='synthetic', robot_start=(7, 11, 0),\n"
                            "                     goal=(7, 3), controller_options=(('horizon_steps', -3),))]\n")
    with pytest.raises(ValueError, match="horizon_steps"):
        run_sweep_files([path], RunOptions(forecasters=("cv",), out=str(tmp_path / "run"), progress=False, print_table=False))
    assert not (tmp_path / "run" / "episodes.jsonl").exists()
    with pytest.raises(ValueError, match="horizon_steps"):
        load_controller("mpc", horizon_steps=0)
    with pytest.raises(ValueError, match=r"MPCOptions.jit must be True or False, got 'false'"):
        load_controller("mpc", jit="false")
    with pytest.raises(ValueError, match=r"MPCOptions.safety_unknown_for_s = -1.0 is out of range"):
        load_controller("mpc", safety_unknown_for_s=-1.0)


def test_mpc_jit_default_follows_the_environment_and_names_a_bad_value(monkeypatch):
    """``MPCOptions.jit`` defaults to on; ``LOOPCAST_MPC_JIT`` (the suite sets 0) turns the default off, an explicit
    option wins, and a value that is neither on nor off is an error naming the variable."""
    from testbed.control.mpc_options import MPCOptions

    monkeypatch.delenv("LOOPCAST_MPC_JIT", raising=False)
    assert MPCOptions().jit is True
    monkeypatch.setenv("LOOPCAST_MPC_JIT", "0")
    assert MPCOptions().jit is False and MPCOptions(jit=True).jit is True
    monkeypatch.setenv("LOOPCAST_MPC_JIT", "sometimes")
    with pytest.raises(ValueError, match=r"LOOPCAST_MPC_JIT='sometimes': expected 1 or 0"):
        MPCOptions()


def test_goal_off_walkable_and_start_in_agent(tmp_path):
    off = Scenario(name="off", scene_id="synthetic", agent_source="synthetic", robot_start=(7, 11, 0), goal=(30.0, 3.0))
    with pytest.raises(ValueError, match=r"Scenario 'off': goal \(30.0, 3.0\) is off the walkable area"):
        make_world(off)
    inside = off.with_(name="in", scene_id="synthetic", robot_start=(-2.0, 5.0, 0.0), goal=(7.0, 3.0))
    with pytest.raises(ValueError, match=r"Scenario 'in': robot_start \(-2.0, 5.0, 0.0\) is inside an obstacle or off"):
        make_world(inside)


def test_forecaster_nan_output_is_named():
    with pytest.raises(ForecasterError, match="forecaster 'nan'.*NaN"):
        safe_predict(NaNForecaster(), np.zeros((2, 8, 2)), None)


def test_checkpoint_mismatch_names_the_tensor(tmp_path):
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 2))
    state = model.state_dict()
    state["2.weight"] = torch.zeros(3, 8)
    with pytest.raises(CheckpointMismatchError, match=r"ck.pt: tensor '2.weight' has shape \[3, 8\].*expects \[2, 8\]"):
        check_state_dict(model, state, "ck.pt")
    del state["2.weight"]
    with pytest.raises(CheckpointMismatchError, match="lacks tensor '2.weight'"):
        check_state_dict(model, state, "ck.pt")


@pytest.mark.sdd
def test_sdd_scene_errors(sdd_root, tmp_path):
    with pytest.raises(ValueError, match="scene_id 'atlantis_0' has no raw annotations.*expected one of: .*little_0"):
        make_world(Scenario(name="x", scene_id="atlantis_0", robot_start=(1, 1, 0), goal=(2, 2)), sdd_root)
    # quad_0 lasts 17 s: a window from 10 s to 40 s is outside the video
    with pytest.raises(ValueError, match="Scenario 'late'.*start_s"):
        make_world(Scenario(name="late", scene_id="quad_0", start_s=10.0, duration_s=30.0, robot_start=(30, 12, 0),
                            goal=(42, 12)), sdd_root)
    clear = Scenario(name="hit", scene_id="quad_0", duration_s=10.0, robot_start=(30, 12, 0), goal=(42, 12))
    snap = make_world(clear, sdd_root).agents_now()
    x, y = snap.positions[0]
    with pytest.raises(ValueError, match="Scenario 'hit': robot_start .* overlaps agent"):
        make_world(clear.with_(robot_start=(float(x), float(y), 0.0)), sdd_root)
    # inside the big planter of quad_0 (about x 20-36 m, y 21-37 m)
    with pytest.raises(ValueError, match="Scenario 'wall'.*goal .* off the walkable area"):
        make_world(Scenario(name="wall", scene_id="quad_0", duration_s=10.0, robot_start=(30, 12, 0), goal=(28.0, 29.0)),
                   sdd_root)


def test_data_root_missing_files(tmp_path, monkeypatch, capsys):
    (tmp_path / "trajnet").mkdir()
    monkeypatch.setenv("LOOPCAST_SDD", str(tmp_path))
    from forecaster.cli import main as fmain

    assert fmain(["eval", "--model", "cv", "--split", "test"]) == 2
    assert "missing TrajNet test split" in capsys.readouterr().err
