"""The env's actions: invalid ones raise before anything moves, and every step goes through the one
episode core (testbed/runs/episode.py), so an env episode is the same simulation as ``testbed run``'s."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import testbed.env  # noqa: F401 - registers the ids
from testbed.env import SDDCrowdNavEnv
from testbed.placement import circle_crossing
from testbed.runs.episode import Episode
from testbed.world.physics import World


@pytest.mark.parametrize("action, bad", [([np.nan, 0.0], "v_mps"), ([0.5, np.inf], "omega_radps"),
                                         ([-np.inf, np.nan], "v_mps and omega_radps")])
def test_non_finite_action_raises_and_moves_nothing(action, bad):
    env = gym.make("loopcast/CircleCrossing-v0")
    env.reset(seed=0)
    env.step(np.array([0.5, 0.1], np.float32))
    w = env.unwrapped.world
    t, pose, clipped = w.time_s, w.robot.as_array().copy(), w.clipped_count
    with pytest.raises(ValueError, match=rf"action \[.*\] has a non-finite {bad}; expected 2 finite numbers "
                                         r"\(v_mps, omega_radps\) in Box"):
        env.step(np.array(action, np.float32))
    assert w.time_s == t and w.clipped_count == clipped and np.array_equal(w.robot.as_array(), pose)
    _, _, _, _, info = env.step(np.array([0.5, 0.1], np.float32))  # the env is still usable
    assert info["time_s"] == pytest.approx(t + w.dt_s)


@pytest.mark.parametrize("action", [[1.0], [0.1, 0.2, 0.3], "fast"])
def test_wrong_shape_or_type_action_raises(action):
    env = SDDCrowdNavEnv(circle_crossing(duration_s=2.0))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expected 2 finite numbers"):
        env.step(action)
    assert env.world.time_s == 0.0


def test_out_of_box_finite_action_is_clipped_and_counted():
    env = SDDCrowdNavEnv(circle_crossing(duration_s=2.0))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([50.0, 0.0], np.float32))
    assert info["clipped"] and info["clipped_count"] == 1 and info["command"][0] <= env.scenario.robot.v_max_mps


def test_flat_normalised_maps_the_unit_box_onto_v_omega():
    env = testbed.env.flat_normalised(SDDCrowdNavEnv(circle_crossing(duration_s=2.0)))
    lim = env.unwrapped.scenario.robot
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32 and obs in env.observation_space
    back = gym.spaces.unflatten(env.unwrapped.observation_space, obs)
    np.testing.assert_array_equal(back["goal"], np.asarray(env.unwrapped.scenario.goal, np.float32))
    env.step(np.array([1.0, -1.0], np.float32))
    assert env.unwrapped.episode.world.recorder.requested[-1] == pytest.approx((lim.v_max_mps, -lim.omega_max_radps))
    with pytest.raises(ValueError, match="non-finite v_mps"):  # NaN survives the rescaling and still raises
        env.step(np.array([np.nan, 0.0], np.float32))


def test_env_steps_through_the_one_episode_core(monkeypatch):
    """One World.step per env.step, made by Episode.advance; the env's episode equals the core's
    episode driven by the same commands (same robot path, commands and forecasts)."""
    calls = {"world": 0, "advance": 0}
    world_step, advance = World.step, Episode.advance

    def counted_world_step(self, *a, **k):
        calls["world"] += 1
        return world_step(self, *a, **k)

    def counted_advance(self, *a, **k):
        calls["advance"] += 1
        return advance(self, *a, **k)

    monkeypatch.setattr(World, "step", counted_world_step)
    monkeypatch.setattr(Episode, "advance", counted_advance)
    sc = circle_crossing(duration_s=3.0)
    env = SDDCrowdNavEnv(sc, forecaster="cv")
    env.reset(seed=4)
    commands = [(0.3 + 0.02 * i, 0.4 * np.sin(i / 3.0)) for i in range(25)]
    for c in commands:
        env.step(np.array(c, np.float32))
    assert calls == {"world": 25, "advance": 25}
    core = Episode(sc.with_(seed=4), env.forecaster, None)
    for c in commands:
        core.step((float(np.float32(c[0])), float(np.float32(c[1]))))
    a, b = env.episode.record("env"), core.record("env")
    np.testing.assert_array_equal(a.robot, b.robot)
    np.testing.assert_array_equal(a.commands, b.commands)
    np.testing.assert_array_equal(a.arrays["fc_rows"], b.arrays["fc_rows"])
