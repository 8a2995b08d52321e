"""The env as an RL library sees it: stable-baselines3 (the ``dev`` extra) checks and trains on
``flat_normalised(env)``; its checker warns 5 times on the raw Dict env, never on the wrapped one."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from testbed.env import SDDCrowdNavEnv, flat_normalised
from testbed.placement import circle_crossing

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is in the dev extra: pip install -e .[dev]")
from stable_baselines3.common.env_checker import check_env  # noqa: E402


def _checker_warnings(env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    return [f"{w.category.__name__}: {w.message}" for w in caught]


def test_sb3_check_env_is_silent_on_the_wrapped_env_only():
    raw = SDDCrowdNavEnv(circle_crossing(duration_s=2.0))
    found = _checker_warnings(raw)
    assert len(found) == 5 and any("agents" in w for w in found) and any("[-1, 1]" in w for w in found), found
    assert _checker_warnings(flat_normalised(SDDCrowdNavEnv(circle_crossing(duration_s=2.0)))) == []


def test_ppo_trains_512_steps_and_rolls_out_an_episode():
    import torch
    from stable_baselines3 import PPO

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = flat_normalised(SDDCrowdNavEnv(circle_crossing(duration_s=3.0)))  # 30-step episodes
        model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=2, policy_kwargs={"net_arch": [16, 16]},
                    device="cpu", seed=0, verbose=0)
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=512)
        assert model.num_timesteps == 512
        assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))  # it did learn something
        obs, _ = env.reset(seed=1)
        done, steps = False, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            assert action in env.action_space
            obs, reward, terminated, truncated, info = env.step(action)
            assert np.isfinite(reward) and obs in env.observation_space
            done, steps = terminated or truncated, steps + 1
        assert 1 <= steps <= 30 and len(env.unwrapped.episode.record("ppo").times_s) == steps + 1
    finally:
        torch.set_num_threads(threads)
