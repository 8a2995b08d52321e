"""The episode runner and sweep: metrics equal hand computations, contacts counted once per onset,
a crashing forecaster fails only its own episodes, a half-finished run resumes without duplicates."""

import json
import math

import numpy as np
import pytest

from forecaster.api import Prediction
from testbed import Scenario, SyntheticCrowd
from testbed.world.sources import make_world
from testbed.runs.episode import EpisodeConfig, run_episode
from testbed.runs.metrics import episode_metrics
from testbed.models_for_tests import CrashingForecaster  # noqa: F401  (import path used by the sweep)
from testbed.models_for_tests import StandStill
from testbed.runs.results import read_records
from testbed.runs.sweep import expand, run_sweep
from forecaster.models.baselines import ConstantVelocity



class Forward:
    name = "forward"

    def reset(self, scenario, scene):
        pass

    def act(self, observation, forecast):
        return 1.0, 0.0


def plaza(name="p", duration=8.0, agents=6, seed=0, start=(7.0, 11.5, -math.pi / 2), goal=(7.0, 2.5)):
    return Scenario(name=name, scene_id="synthetic", agent_source="synthetic", duration_s=duration, robot_start=start,
                    goal=goal, crowd_mode="replay", seed=seed,
                    synthetic=SyntheticCrowd(layout="circle", num_agents=agents, radius_m=4.0, plaza_size_m=14.0))


def test_runner_metrics_equal_hand_computation():
    sc = plaza(duration=10.0)
    rec = run_episode(sc, ConstantVelocity(), Forward(), key="k")
    assert rec.ok, rec.reason
    # replay the recorded commands in a fresh world and measure surface distances by hand
    world = make_world(sc)
    hand = []
    snap = world.agents_now()
    hand.append(np.min(np.linalg.norm(snap.positions - world.robot.position, axis=1) - snap.radii - sc.robot.radius_m))
    for v, w in rec.commands:
        world.step(v, w)
        snap = world.agents_now()
        hand.append(np.min(np.linalg.norm(snap.positions - world.robot.position, axis=1) - snap.radii - sc.robot.radius_m)
                    if len(snap.ids) else np.inf)
    m = episode_metrics(rec)
    assert m["min_distance_m"] == pytest.approx(min(hand), abs=1e-6)
    assert m["intrusion_time"] == pytest.approx(np.mean(np.array(hand) < 0.5), abs=1e-9)
    xy = np.array(rec.robot)[:, :2]
    reached = np.nonzero(np.linalg.norm(xy - np.array(sc.goal), axis=1) <= sc.goal_tolerance_m)[0]
    end = reached[0] + 1 if reached.size else len(xy)
    length = np.linalg.norm(np.diff(xy[:end], axis=0), axis=1).sum()
    if reached.size:
        assert m["path_ratio"] == pytest.approx(length / (np.linalg.norm(xy[0] - np.array(sc.goal)) - sc.goal_tolerance_m))
    # the runner issued a forecast every 0.4 s
    assert len(rec.forecaster_ms) == math.ceil(len(rec.commands) / 4)


def test_agent_walking_into_stopped_robot_counts_one_onset_not_at_fault():
    # one agent on the circle walks straight through the centre, where the robot stands
    sc = plaza(duration=10.0, agents=1, start=(7.0, 7.0, 0.0), goal=(7.0, 1.0))
    rec = run_episode(sc, ConstantVelocity(), StandStill(), key="k")
    assert rec.ok, rec.reason
    onsets = [c for c in rec.contacts if c.kind == "agent"]
    assert len(onsets) == 1
    assert not onsets[0].at_fault and onsets[0].end_s is not None
    m = episode_metrics(rec)
    assert m["agent_collisions"] == 1 and m["at_fault"] == 0 and m["min_distance_m"] < 0


def test_crashing_forecaster_fails_only_its_episodes(tmp_path):
    scen = [plaza(f"p{i}", duration=2.0, seed=i) for i in range(2)]
    tasks = expand("plaza.py", "h", scen, ["cv", "testbed.models_for_tests:CrashingForecaster"], "straight")
    run_sweep(tasks, tmp_path, progress=False)
    recs = {r.key: r for r in read_records(tmp_path)}
    assert len(recs) == 4
    crashed = [r for r in recs.values() if "Crashing" in r.key]
    assert all(not r.ok and "raised RuntimeError: deliberate crash" in r.reason for r in crashed)
    assert all(r.ok for r in recs.values() if r.meta["forecaster"] == "cv")


def test_half_finished_run_resumes_without_duplicates(tmp_path):
    scen = [plaza(f"p{i}", duration=2.0, seed=i) for i in range(3)]
    tasks = expand("plaza.py", "h", scen, ["cv", "static"], "straight")
    assert run_sweep(tasks[:2], tmp_path, progress=False) == 2
    assert run_sweep(tasks, tmp_path, progress=False) == 4
    keys = [json.loads(line)["key"] for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert sorted(keys) == sorted(t.key for t in tasks) and len(keys) == len(set(keys))
    # the same key with a changed scenario (another goal) is not skipped
    moved = expand("plaza.py", "h", [s.with_(goal=(7.0, 3.0)) for s in scen[:1]], ["cv"], "straight")
    assert moved[0].key == tasks[0].key
    assert run_sweep(moved, tmp_path, progress=False) == 1


def test_latency_delays_the_forecast():
    """With a fixed 0.3 s latency the controller sees no forecast for the first 3 steps."""
    seen = []

    class Spy(StandStill):
        def act(self, observation, forecast):
            seen.append(int(np.sum(forecast.valid)))
            return 0.0, 0.0

    run_episode(plaza(duration=1.0), ConstantVelocity(), Spy(), config=EpisodeConfig(latency="fixed", fixed_latency_s=0.3))
    assert seen[:3] == [0, 0, 0] and seen[3] > 0


def test_forecast_is_aligned_to_observation_slots():
    """Row i of the forecast the controller sees belongs to the agent in observation slot i."""
    checks = []

    class Check(StandStill):
        def act(self, observation, forecast):
            ok = forecast.valid
            if ok.any():
                start = forecast.trajectories[ok, 0, 0]  # positions when issued
                drift = np.linalg.norm(start - observation.agent_positions[ok], axis=1)
                checks.append(float(drift.max()))  # agents move < 1.5 m/s * 0.4 s since issue
            return 0.0, 0.0

    run_episode(plaza(duration=3.0, agents=6), ConstantVelocity(), Check())
    assert checks and max(checks) < 0.6


@pytest.mark.sdd
def test_in_episode_accuracy_is_scored_against_what_agents_did(sdd_root):
    """Replay: the oracle's in-episode minADE is 0 (the log is what happened); CV is scored above 0."""
    from forecaster.models.baselines import Oracle
    from testbed.control import load_controller

    sc = Scenario(name="q", scene_id="quad_1", duration_s=12.0, robot_start=(30.0, 12.0, 0.0), goal=(42.0, 12.0))
    ctrl = load_controller("straight")
    replay = run_episode(sc, Oracle(), ctrl, data=sdd_root)
    m = episode_metrics(replay)
    assert len(replay.forecast_min_ade_m) > 10 and m["episode_min_ade_m"] == pytest.approx(0.0, abs=1e-9)
    assert episode_metrics(run_episode(sc, ConstantVelocity(), ctrl, data=sdd_root))["episode_min_ade_m"] > 0.05
