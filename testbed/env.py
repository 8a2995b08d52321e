"""Gymnasium environments over the World: ``loopcast/SDDCrowdNav-v0`` and ``loopcast/CircleCrossing-v0``.

A thin layer (DESIGN.md lesson 3): ``reset`` builds a World from the Scenario, ``step`` calls
``World.step``. Observation (a Dict, M = ``scenario.max_observed_agents``, nearest first):

* ``robot`` float32 [5]: x_m, y_m, theta_rad, v_mps, omega_radps;  ``goal`` float32 [2];
* ``agents`` float32 [M, 8, 2]: the last 8 positions (0.4 s apart, oldest first, ending now,
  world metres) of the nearest agents, zero where ``agent_mask`` [M, 8] (int8) is 0;
* ``agent_velocity`` float32 [M, 2], ``agent_radius`` float32 [M] (0 for empty slots).

With ``forecaster`` (a name, ``package.module:ClassName`` or an instance) the env runs the episode
core's forecast schedule every 0.4 s and returns the forecast the agent may act on in
``info['forecast']`` (a ``Forecast`` aligned to the observation's slots): the same loop as
``testbed run``, with the agent's action as the command.

Reward (RewardConfig, after CrowdNav, Chen et al. 2019): progress towards the goal in metres,
+``goal_reward`` on arrival, −``collision_penalty`` for every step the robot overlaps an agent
or obstacle, and the discomfort term −``proximity_weight`` × (``proximity_m`` − d) × dt while
the nearest agent's surface distance d is below ``proximity_m``. ``terminated`` at the goal (or
at a contact onset with ``scenario.end_on_collision``); ``truncated`` at the time limit.

Actions: (v_mps, omega_radps). A finite action outside the box is clipped to the robot's limits
(speed, turn rate, acceleration) and counted (``info['clipped']``, ``info['clipped_count']``); a NaN
or inf action, or one that is not two numbers, raises ``ValueError`` before anything moves
(gymnasium's convention: an invalid action is the caller's bug, not a command to guess at).

For RL libraries (stable-baselines3's ``check_env`` warns on the Dict's 2-D/3-D boxes and the
un-normalised action box): ``flat_normalised(env)`` applies gymnasium's own ``RescaleAction`` to
[-1, 1]² and ``FlattenObservation`` (one float32 vector; ``gymnasium.spaces.unflatten`` inverts it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FlattenObservation, RescaleAction

from forecaster.api import Forecaster
from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS
from testbed.control.base import Forecast
from testbed.placement import busiest_line, circle_crossing
from testbed.runs.episode import Episode, EpisodeConfig
from testbed.scenario.spec import Scenario
from testbed.world.crowd import CrowdParams
from testbed.world.physics import StepResult, World
from testbed.world.sources import make_world

BOUND_M = 1.0e4  # finite bounds of position boxes (gymnasium warns on infinite ones)


@dataclass(frozen=True)
class RewardConfig:
    """Attributes:
        progress_weight: reward per metre of progress towards the goal.
        goal_reward: bonus on reaching the goal (CrowdNav: 1).
        collision_penalty: per step in contact with an agent or obstacle (CrowdNav: 0.25).
        proximity_m: discomfort distance (CrowdNav: 0.2 m).
        proximity_weight: discomfort factor per second (CrowdNav: 0.5).
    """

    progress_weight: float = 1.0
    goal_reward: float = 1.0
    collision_penalty: float = 0.25
    proximity_m: float = 0.2
    proximity_weight: float = 0.5


class SDDCrowdNavEnv(gym.Env):
    """Robot navigation among an SDD crowd (or the synthetic one), built from a ``Scenario``.

    ``scenario`` None uses ``busiest_line('little_0')`` (needs the SDD root). ``reset(seed=s)``
    sets the scenario's seed (the synthetic crowd's placement); ``reset()`` continues with
    seed + 1 (the first one, or one that switches scenario, uses the scenario's own seed).
    ``options={'scenario': Scenario}`` switches scenario (same max_observed_agents). ``forecaster``
    (name, import path or instance; None: no forecasts) and ``episode`` (EpisodeConfig) set the loop.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Scenario | None = None, data: str | Path | None = None, render_mode: str | None = None,
                 reward: RewardConfig = RewardConfig(), crowd_params: CrowdParams = CrowdParams(),
                 forecaster: str | Forecaster | None = None, episode: EpisodeConfig = EpisodeConfig()) -> None:
        self.scenario = scenario if scenario is not None else self._default_scenario(data)
        if isinstance(forecaster, str):
            from testbed import plugins

            forecaster = plugins.forecaster(forecaster)
        self.forecaster, self.episode_config = forecaster, episode
        self.episode: Episode | None = None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}, expected None or one of {self.metadata['render_modes']}")
        self.data, self.render_mode, self.reward_config, self.crowd_params = data, render_mode, reward, crowd_params
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.scenario.dt_s))}
        lim = self.scenario.robot
        self.action_space = spaces.Box(np.array([lim.v_min_mps, -lim.omega_max_radps], np.float32),
                                       np.array([lim.v_max_mps, lim.omega_max_radps], np.float32), dtype=np.float32)
        m = self.scenario.max_observed_agents
        self.observation_space = spaces.Dict({
            "robot": spaces.Box(np.array([-BOUND_M, -BOUND_M, -4.0, min(lim.v_min_mps, 0.0), -lim.omega_max_radps], np.float32),
                                np.array([BOUND_M, BOUND_M, 4.0, max(lim.v_max_mps, 0.0), lim.omega_max_radps], np.float32),
                                dtype=np.float32),
            "goal": spaces.Box(-BOUND_M, BOUND_M, (2,), np.float32),
            "agents": spaces.Box(-BOUND_M, BOUND_M, (m, HISTORY_STEPS, 2), np.float32),
            "agent_mask": spaces.MultiBinary([m, HISTORY_STEPS]),
            "agent_velocity": spaces.Box(-100.0, 100.0, (m, 2), np.float32),
            "agent_radius": spaces.Box(0.0, 100.0, (m,), np.float32),
        })
        self.world: World | None = None
        self._episode_seed: int | None = None
        self._forecast: Forecast | None = None
        self._renderer = None

    def _default_scenario(self, data: str | Path | None) -> Scenario:
        return busiest_line("little_0", data)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        switched = bool(options and options.get("scenario") is not None)
        if switched:
            new = options["scenario"]
            if new.max_observed_agents != self.scenario.max_observed_agents:
                raise ValueError(f"Scenario {new.name!r}: max_observed_agents {new.max_observed_agents} differs from the "
                                 f"environment's {self.scenario.max_observed_agents} (the observation space is fixed)")
            if new.scene_id != self.scenario.scene_id:
                self._renderer = None
            self.scenario = new
        if seed is not None:
            self._episode_seed = int(seed)
        else:
            self._episode_seed = self.scenario.seed if self._episode_seed is None or switched else self._episode_seed + 1
        scenario = self.scenario.with_(seed=self._episode_seed)
        self.world = make_world(scenario, self.data, self.crowd_params, self.episode_config.recorder)
        self.episode = Episode(scenario, self.forecaster, None, config=self.episode_config, world=self.world)
        self.episode.prepare()
        self._forecast = None
        return self._observation(), self._info(None)

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        command = self._command(action)
        before = self.world.goal_distance_m
        res = self.episode.advance(command)
        if not self.episode.done:
            self.episode.prepare()  # the forecast the agent may act on at its next decision
        rc = self.reward_config
        reward = rc.progress_weight * (before - self.world.goal_distance_m)
        if res.in_contact:
            reward -= rc.collision_penalty
        if res.min_dist_agents_m < rc.proximity_m:
            reward -= rc.proximity_weight * (rc.proximity_m - max(res.min_dist_agents_m, 0.0)) * self.world.dt_s
        terminated = self.episode.terminated or self.episode.stopped
        if self.world.reached_goal:
            reward += rc.goal_reward
        truncated = self.world.done and not terminated
        return self._observation(), float(reward), bool(terminated), bool(truncated), self._info(res)

    def _command(self, action: Any) -> tuple[float, float]:
        """The action as (v, omega), checked before the world moves; finite out-of-box values are the
        world's to clip and count, but NaN/inf would silently become some command, so they raise."""
        expected = f"expected 2 finite numbers (v_mps, omega_radps) in {self.action_space}"
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{type(self).__name__}.step: action {action!r} is not numeric; {expected}") from e
        if a.size != 2:
            raise ValueError(f"{type(self).__name__}.step: action {action!r} has shape {a.shape}; {expected}")
        a = a.reshape(2)
        bad = [name for name, x in zip(("v_mps", "omega_radps"), a) if not np.isfinite(x)]
        if bad:
            raise ValueError(f"{type(self).__name__}.step: action {a.tolist()} has a non-finite {' and '.join(bad)}; "
                             f"{expected} (finite values outside it are clipped and counted in info['clipped_count'])")
        return float(a[0]), float(a[1])

    def set_forecast(self, forecast: Forecast | None) -> None:
        """Forecast to draw in the next frames (slots as in the observation; modes faded by probability)."""
        self._forecast = forecast

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        if self._renderer is None:
            from testbed.render import FrameRenderer

            self._renderer = FrameRenderer(self.world.scene)
        return self._renderer.draw(self.world, self._forecast if self._forecast is not None else self.episode.forecast_seen)

    def _observation(self) -> dict[str, np.ndarray]:
        w = self.world
        assert w is not None
        slots = w.observation_slots()
        m = len(slots)
        agents = np.zeros((m, HISTORY_STEPS, 2), np.float32)
        mask = np.zeros((m, HISTORY_STEPS), np.int8)
        vel = np.zeros((m, 2), np.float32)
        rad = np.zeros(m, np.float32)
        used = slots >= 0
        if used.any():
            hist = w.histories(slots[used], HISTORY_STEPS, FORECAST_DT_S)
            ok = np.isfinite(hist).all(axis=2)
            agents[used] = np.clip(np.nan_to_num(hist), -BOUND_M, BOUND_M)
            mask[used] = ok
            obs = w.control_observation()
            vel[used] = np.clip(obs.agent_velocities[used], -100.0, 100.0)
            rad[used] = obs.agent_radius_m[used]
        robot = w.robot.as_array()
        box = self.observation_space["robot"]
        return {"robot": np.clip(robot, box.low, box.high).astype(np.float32),
                "goal": np.asarray(self.scenario.goal, np.float32), "agents": agents, "agent_mask": mask,
                "agent_velocity": vel, "agent_radius": rad}

    def _info(self, res: StepResult | None) -> dict[str, Any]:
        w = self.world
        assert w is not None
        d_ag, d_ob = w.surface_distances()
        info: dict[str, Any] = {"time_s": w.time_s, "goal_distance_m": w.goal_distance_m, "min_dist_agents_m": d_ag,
                                "min_dist_obstacles_m": d_ob, "reached_goal": w.reached_goal, "clipped_count": w.clipped_count}
        if self.forecaster is not None and self.episode is not None:
            info["forecast"] = self.episode.forecast_seen
        if res is not None:
            info.update(clipped=res.clipped, command=res.command, contact_onsets=[e.to_dict() for e in res.contact_onsets],
                        contact_ends=[e.to_dict() for e in res.contact_ends], in_contact=res.in_contact)
        return info


class CircleCrossingEnv(SDDCrowdNavEnv):
    """The embedded default: CrowdNav circle crossing on the synthetic plaza (no data needed)."""

    def _default_scenario(self, data: str | Path | None) -> Scenario:
        return circle_crossing()


def flat_normalised(env: gym.Env) -> gym.Env:
    """``env`` as MLP policies expect it, from gymnasium's own wrappers: actions in [-1, 1]² mapped affinely
    onto the (v, omega) box (-1 is v_min_mps, i.e. standing still, and -omega_max), and the Dict observation
    flattened to one float32 vector (keys in sorted order: agent_mask, agent_radius, agent_velocity, agents,
    goal, robot). stable-baselines3's ``check_env`` is silent on it; usable as ``make_vec_env(wrapper_class=...)``.
    The bounds are float32 because RescaleAction warns about float64 ones."""
    return FlattenObservation(RescaleAction(env, np.float32(-1.0), np.float32(1.0)))
