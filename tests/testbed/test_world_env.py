"""The gymnasium environments, rendering and video."""

from __future__ import annotations

import warnings

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import testbed.env  # noqa: F401 - registers the ids
from testbed.control.base import Forecast
from testbed.env import RewardConfig, SDDCrowdNavEnv
from testbed.placement import circle_crossing
from testbed.video import write_mp4


def _check(env_id: str, **kwargs) -> gym.Env:
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's advice to normalise the (v, ω) box
        check_env(env.unwrapped)
    return env


def test_check_env_circle_crossing():
    env = _check("loopcast/CircleCrossing-v0")
    obs, _ = env.reset(seed=3)
    assert obs in env.observation_space
    # 6 agents, observed now only (the synthetic crowd has no past before the start)
    assert obs["agent_mask"][:6, -1].all() and not obs["agent_mask"][:6, :-1].any() and not obs["agent_mask"][6:].any()
    assert obs["agent_radius"][:6] == pytest.approx(0.3) and (obs["agent_radius"][6:] == 0).all()


@pytest.mark.sdd
def test_check_env_sdd(sdd_root):
    env = _check("loopcast/SDDCrowdNav-v0", data=str(sdd_root))
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info["time_s"] == 0.0
    assert obs["agent_mask"].any()  # little_0 has agents at t=0, with history before the start
    frame = env.unwrapped.__class__(env.unwrapped.scenario, str(sdd_root), render_mode="rgb_array")
    frame.reset()
    img = frame.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and max(img.shape[:2]) == 720


def test_reward_progress_goal_and_truncation():
    from testbed.scenario.spec import SyntheticCrowd

    sc = circle_crossing(crowd_mode="replay", duration_s=3.0).with_(synthetic=SyntheticCrowd(num_agents=0), goal=(7.0, 9.0))
    env = SDDCrowdNavEnv(sc, reward=RewardConfig())
    env.reset(seed=0)
    total, terminated, truncated, steps = 0.0, False, False, 0
    while not (terminated or truncated):
        _, r, terminated, truncated, info = env.step(np.array([1.2, 0.0], np.float32))
        total += r
        steps += 1
    assert terminated and not truncated and info["reached_goal"]
    assert total == pytest.approx(2.5 - info["goal_distance_m"] + 1.0, abs=1e-6)  # progress + goal bonus
    env.reset()
    for _ in range(30):
        _, r, terminated, truncated, _ = env.step(np.array([0.0, 0.0], np.float32))
    assert truncated and not terminated and r == 0.0


def test_collision_penalty_and_end_on_collision():
    sc = circle_crossing(crowd_mode="replay", duration_s=10.0)
    env = SDDCrowdNavEnv(sc.with_(end_on_collision=True))
    env.reset(seed=0)
    done, info, r = False, {}, 0.0
    for _ in range(100):  # straight up the middle of the circle: the crowd meets the robot
        _, r, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated or truncated:
            done = terminated
            break
    assert done and info["contact_onsets"] and r < 0


def test_render_with_forecast_and_video(tmp_path):
    env = gym.make("loopcast/CircleCrossing-v0", render_mode="rgb_array")
    env.reset(seed=1)
    for _ in range(5):
        env.step(np.array([0.8, 0.0], np.float32))
    plain = env.render()
    obs = env.unwrapped.world.control_observation()
    m = len(obs.agent_radius_m)
    traj = np.zeros((m, 2, 13, 2))
    traj[:, :, :, 0] = np.linspace(2.0, 12.0, 13)
    traj[:, 1, :, 1] = 9.0
    traj[:, 0, :, 1] = 4.0
    env.unwrapped.set_forecast(Forecast(traj, np.tile([0.9, 0.1], (m, 1)), obs.agent_radius_m, np.arange(m) < 2))
    drawn = env.render()
    assert plain.shape == drawn.shape == (720, 720, 3) and (plain != drawn).any()
    frames = [drawn, plain, drawn]
    path = write_mp4(frames, tmp_path / "ep.mp4", fps=10)
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 3
    with pytest.raises(ValueError, match="expected"):
        write_mp4([plain, plain[:10]], tmp_path / "bad.mp4")


def test_render_example_synthetic(tmp_path):
    from testbed.render import PANEL_PX, render_example

    png, mp4 = render_example("synthetic", tmp_path / "f.png", tmp_path / "f.mp4", seconds=2.0)
    assert cv2.imread(str(png)).shape == (720, 720 + PANEL_PX, 3) and mp4.stat().st_size > 1000  # + the legend panel


@pytest.mark.sdd
def test_render_example_sdd(tmp_path, sdd_root):
    from testbed.render import render_example

    png, mp4 = render_example("little_0", tmp_path / "f.png", None, sdd_root, seconds=2.0)
    assert cv2.imread(str(png)) is not None and mp4 is None


def test_gym_make_after_import_testbed_and_module_prefix():
    import subprocess
    import sys

    code = ("import gymnasium as gym, testbed\n"
            "env = gym.make('loopcast/CircleCrossing-v0'); env.reset(seed=0)\n"
            "env2 = gym.make('testbed:loopcast/CircleCrossing-v0'); env2.reset(seed=0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-800:]
    code = "import gymnasium as gym\nenv = gym.make('testbed:loopcast/CircleCrossing-v0'); env.reset(seed=0)\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-800:]


def test_env_runs_a_forecaster_through_the_episode_core():
    """With a forecaster the env issues forecasts every 0.4 s, aligned to the observation's slots."""
    import gymnasium as gym

    env = gym.make("loopcast/CircleCrossing-v0", forecaster="cv")
    obs, info = env.reset(seed=0)
    fc = info["forecast"]
    slots = env.unwrapped.world.observation_slots()
    assert fc.valid.sum() == (slots >= 0).sum() == 6  # every observed pedestrian is forecast at t=0
    assert fc.trajectories.shape == (len(slots), 1, 13, 2)
    row = int(np.flatnonzero(fc.valid)[0])
    np.testing.assert_allclose(fc.trajectories[row, 0, 0], obs["agents"][row, -1], atol=1e-5)
    for _ in range(4):
        obs, _, _, _, info = env.step(np.array([0.5, 0.0], np.float32))
    assert info["forecast"].age_s == pytest.approx(0.0)  # a new forecast at t = 0.4 s
    env.step(np.array([0.5, 0.0], np.float32))
    _, _, _, _, info = env.step(np.array([0.5, 0.0], np.float32))
    assert info["forecast"].age_s == pytest.approx(0.2)
    rec = env.unwrapped.episode.record("env")
    assert len(rec.forecaster_ms) == 2 and rec.arrays["fc_rows"].tolist() == [6, 6]
