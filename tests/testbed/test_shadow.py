"""The shadow forecaster (``--shadow``): scored on the very rows of every forecast, never seen by the
controller, so the episode is unchanged and the paired accuracy difference has a known answer."""

import numpy as np
import pytest

from forecaster.models.baselines import ConstantVelocity, Oracle
from testbed import Scenario
from testbed.runs.episode import EpisodeConfig, run_episode
from testbed.runs.metrics import episode_metrics
from testbed.runs.report import summarize_run
from testbed.runs.sweep import expand, pending_tasks, run_sweep
from tests.testbed.test_episode_runner import plaza


def test_shadow_of_itself_scores_the_same_rows_and_changes_nothing():
    sc = plaza(duration=8.0, agents=6)
    from testbed.control import load_controller

    plain = run_episode(sc, ConstantVelocity(), load_controller("straight"))
    shadowed = run_episode(sc, ConstantVelocity(), load_controller("straight"), shadow=ConstantVelocity())
    assert plain.shadow_min_ade_m == [] and np.isnan(episode_metrics(plain)["min_ade_vs_shadow_m"])
    assert shadowed.robot == plain.robot and shadowed.forecast_min_ade_m == plain.forecast_min_ade_m
    assert len(shadowed.shadow_min_ade_m) == len(shadowed.forecast_min_ade_m) > 10
    assert shadowed.shadow_min_fde_m == shadowed.forecast_min_fde_m
    assert episode_metrics(shadowed)["min_ade_vs_shadow_m"] == 0.0


@pytest.mark.sdd
def test_an_oracle_shadow_is_exact_so_the_difference_is_the_forecasters_own_error(sdd_root):
    """Replay: the logged future is what happened, so the oracle shadow scores 0 on the same rows, and
    CV's paired difference against it is CV's own in-episode minADE; the robot's path does not change."""
    from testbed.control import load_controller

    sc = Scenario(name="q", scene_id="quad_1", duration_s=8.0, robot_start=(30.0, 12.0, 0.0), goal=(42.0, 12.0))
    plain = run_episode(sc, ConstantVelocity(), load_controller("mpc"), data=sdd_root)
    rec = run_episode(sc, ConstantVelocity(), load_controller("mpc"), data=sdd_root, shadow=Oracle())
    m = episode_metrics(rec)
    assert rec.robot == plain.robot and len(rec.shadow_min_ade_m) > 10
    assert m["shadow_min_ade_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["min_ade_vs_shadow_m"] == pytest.approx(m["episode_min_ade_m"]) and m["episode_min_ade_m"] > 0.05


def test_sweep_records_the_shadow_reruns_without_it_and_reports_it(tmp_path):
    scen = [plaza(f"p{i}", duration=6.0, seed=i) for i in range(2)]
    plain = expand("plaza.py", "h", scen, ["cv"], "straight")
    assert run_sweep(plain, tmp_path, progress=False) == 2
    shadowed = expand("plaza.py", "h", scen, ["cv"], "straight", EpisodeConfig(shadow_forecaster="static"))
    assert len(pending_tasks(shadowed, tmp_path)) == 2  # asked for a shadow: the episodes without one are redone
    assert run_sweep(shadowed, tmp_path, progress=False) == 2 and pending_tasks(shadowed, tmp_path) == []
    summary = summarize_run(tmp_path, trajnet=False)
    row = summary["rows"]["cv"]
    assert row["shadow"] == "static"
    # static predicts standing still: on walkers it is worse than CV on the very same rows
    assert row["metrics"]["min_ade_vs_shadow_m"]["mean"] < -0.1
    assert "(static: " in (tmp_path / "summary.md").read_text()


def test_a_shadow_that_cannot_load_is_named_before_anything_runs(tmp_path):
    from testbed.runs.sweep import validate_tasks

    tasks = expand("plaza.py", "h", [plaza(duration=2.0)], ["cv"], "straight", EpisodeConfig(shadow_forecaster="no-such"))
    with pytest.raises(ValueError, match="no-such"):
        validate_tasks(tasks)


def test_a_config_that_names_a_shadow_gets_it_without_a_loaded_one():
    """The gymnasium env and scripts pass only an EpisodeConfig: the named shadow is loaded, not silently dropped."""
    from testbed.control import load_controller

    rec = run_episode(plaza(duration=8.0), ConstantVelocity(), load_controller("straight"),
                      config=EpisodeConfig(shadow_forecaster="static"))
    assert len(rec.shadow_min_ade_m) == len(rec.forecast_min_ade_m) > 10
    assert episode_metrics(rec)["min_ade_vs_shadow_m"] < 0  # CV beats standing still on walkers
