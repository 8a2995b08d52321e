"""Gymnasium environments over the World: ``loopcast/SDDCrowdNav-v0`` and ``loopcast/CircleCrossing-v0``.

A thin layer (DESIGN.md lesson 3): ``reset`` builds a World from the Scenario, ``step`` calls
``World.step``. Observation (a Dict, M = ``scenario.max_observed_agents``, nearest first):

* ``robot`` float32 [5]: x_m, y_m, theta_rad, v_mps, omega_radps;  ``goal`` float32 [2];
* ``agents`` float32 [M, 8, 2]: the last 8 positions (0.4 s apart, oldest first, ending now,
  world metres) of the nearest agents, zero where ``agent_mask`` [M, 8] (int8) is 0;
* ``agent_velocity`` float32 [M, 2], ``agent_radius`` float32 [M] (0 for empty slots).

Reward (RewardConfig, after CrowdNav, Chen et al. 2019): progress towards the goal in metres,
+``goal_reward`` on arrival, −``collision_penalty`` for every step the robot overlaps an agent
or obstacle, and the discomfort term −``proximity_weight`` × (``proximity_m`` − d) × dt while
the nearest agent's surface distance d is below ``proximity_m``. ``terminated`` at the goal (or
at a contact onset with ``scenario.end_on_collision``); ``truncated`` at the time limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from testbed.control.base import Forecast
from testbed.crowd import CrowdParams, make_world, tracks_from_annotations
from testbed.scenario import Scenario, SyntheticCrowd
from testbed.world import StepResult, World

BOUND_M = 1.0e4  # finite bounds of position boxes (gymnasium warns on infinite ones)
HISTORY_STEPS, HISTORY_DT_S = 8, 0.4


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


def circle_crossing_scenario(duration_s: float = 25.0, crowd_mode: str = "replay", seed: int = 0) -> Scenario:
    """CrowdNav's default: robot from (0, −4) to (0, 4) around the plaza centre, 6 agents on a 4 m circle."""
    cfg = SyntheticCrowd()
    c = cfg.plaza_size_m / 2.0
    return Scenario(name="circle_crossing", scene_id="synthetic", agent_source="synthetic", duration_s=duration_s,
                    robot_start=(c, c - cfg.radius_m, math.pi / 2), goal=(c, c + cfg.radius_m), crowd_mode=crowd_mode,
                    seed=seed, synthetic=cfg, controller="straight")


def default_scenario(scene_id: str = "little_0", data: str | Path | None = None, duration_s: float = 20.0,
                     start_s: float | None = None, crowd_mode: str = "replay") -> Scenario:
    """A ready episode on any scene: a clear start and a goal 8-14 m away along a clear straight line,
    the pair chosen (deterministically) where the most moving logged agents pass near the line.
    ``start_s`` None starts at the first annotated frame."""
    if scene_id == "synthetic":
        return circle_crossing_scenario(duration_s, crowd_mode)
    from forecaster.data.root import resolve_data_root
    from testbed.crowd import _annotations
    from testbed.scene import clearance_map, free_points, load_scene

    root = resolve_data_root(data)
    scene = load_scene(scene_id, root)
    ann = _annotations(scene_id, root)
    start_s = float(ann.frame.min()) / 30.0 if start_s is None else float(start_s)
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, start_s, duration_s, 0.4)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    window = tracks.positions_m[:, tracks.history_steps:]
    moving = np.linalg.norm(np.diff(window, axis=1), axis=2) > 0.3 * 0.4  # parked cars are not traffic
    traffic = window[:, 1:][moving]
    clear = clearance_map(scene)
    pts = free_points(scene, 1.0, max_points=300)
    pts = pts[np.random.default_rng(0).permutation(len(pts))]  # candidates spread over the scene, not row by row
    best, best_score = None, -1
    for s in pts[:60]:
        if len(at0) and np.min(np.linalg.norm(at0 - s, axis=1)) < 2.5:
            continue
        d = np.linalg.norm(pts - s, axis=1)
        for g in pts[(d > 8.0) & (d < 14.0)][:40]:
            line = s + np.linspace(0, 1, 60)[:, None] * (g - s)
            px = np.floor(scene.to_pixels(line)).astype(int)
            if np.min(clear[px[:, 1], px[:, 0]]) < 0.6:
                continue
            score = int(np.sum(_segment_distance(traffic, s, g) < 2.0)) if len(traffic) else 0
            if score > best_score:
                best, best_score = (s, g), score
    if best is None:
        raise ValueError(f"default_scenario: no clear start/goal pair found in scene {scene_id!r}")
    s, g = best
    heading = float(np.arctan2(g[1] - s[1], g[0] - s[0]))
    return Scenario(name=f"{scene_id}_default", scene_id=scene_id, start_s=start_s, duration_s=duration_s,
                    robot_start=(float(s[0]), float(s[1]), heading), goal=(float(g[0]), float(g[1])),
                    crowd_mode=crowd_mode, controller="straight")


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


class SDDCrowdNavEnv(gym.Env):
    """Robot navigation among an SDD crowd (or the synthetic one), built from a ``Scenario``.

    ``scenario`` None uses ``default_scenario()`` (little_0, needs the SDD root). ``reset(seed=s)``
    sets the scenario's seed (the synthetic crowd's placement); ``reset()`` continues with
    seed + 1 (the first one, or one that switches scenario, uses the scenario's own seed).
    ``options={'scenario': Scenario}`` switches scenario (same max_observed_agents).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Scenario | None = None, data: str | Path | None = None, render_mode: str | None = None,
                 reward: RewardConfig = RewardConfig(), crowd_params: CrowdParams = CrowdParams()) -> None:
        self.scenario = scenario if scenario is not None else self._default_scenario(data)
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
        return default_scenario("little_0", data)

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
        self.world = make_world(self.scenario.with_(seed=self._episode_seed), self.data, self.crowd_params)
        self._forecast = None
        return self._observation(), self._info(None)

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(2)
        before = self.world.goal_distance_m
        res = self.world.step(float(a[0]), float(a[1]))
        rc = self.reward_config
        reward = rc.progress_weight * (before - self.world.goal_distance_m)
        if res.in_contact:
            reward -= rc.collision_penalty
        if res.min_dist_agents_m < rc.proximity_m:
            reward -= rc.proximity_weight * (rc.proximity_m - max(res.min_dist_agents_m, 0.0)) * self.world.dt_s
        terminated = self.world.reached_goal or (self.scenario.end_on_collision and bool(res.contact_onsets))
        if self.world.reached_goal:
            reward += rc.goal_reward
        truncated = self.world.done and not terminated
        return self._observation(), float(reward), bool(terminated), bool(truncated), self._info(res)

    def set_forecast(self, forecast: Forecast | None) -> None:
        """Forecast to draw in the next frames (slots as in the observation; modes faded by probability)."""
        self._forecast = forecast

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        if self._renderer is None:
            from testbed.render import FrameRenderer

            self._renderer = FrameRenderer(self.world.scene)
        return self._renderer.draw(self.world, self._forecast)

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
            hist = w.histories(slots[used], HISTORY_STEPS, HISTORY_DT_S)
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
        if res is not None:
            info.update(clipped=res.clipped, command=res.command, contact_onsets=[e.to_dict() for e in res.contact_onsets],
                        contact_ends=[e.to_dict() for e in res.contact_ends], in_contact=res.in_contact)
        return info


class CircleCrossingEnv(SDDCrowdNavEnv):
    """The embedded default: CrowdNav circle crossing on the synthetic plaza (no data needed)."""

    def _default_scenario(self, data: str | Path | None) -> Scenario:
        return circle_crossing_scenario()


def register_envs() -> None:
    """Register the environment ids (idempotent; runs on import of testbed.env)."""
    for env_id, entry in (("loopcast/SDDCrowdNav-v0", "testbed.env:SDDCrowdNavEnv"),
                          ("loopcast/CircleCrossing-v0", "testbed.env:CircleCrossingEnv")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)


register_envs()
