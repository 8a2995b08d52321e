"""Synthetic fixtures for the world tests: an empty plaza, scripted straight-line agents, a world factory.

No SDD data needed: agents are given as (start, velocity) and become AgentTracks on the
simulation grid exactly as logged SDD tracks would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from testbed.world.crowd import AgentTracks, CrowdParams, LoggedCrowd, history_steps_for
from testbed.scenario.spec import RobotLimits
from testbed.scenario.spec import Scenario
from testbed.world.scene import Scene, synthetic_scene
from testbed.world.physics import World

# Limits that let a command take effect within one step (contact tests need known speeds).
SNAPPY = RobotLimits(accel_max_mps2=100.0, alpha_max_radps2=100.0, v_max_mps=3.0, omega_max_radps=3.0)


@dataclass(frozen=True)
class Walker:
    """A scripted agent: position start + velocity * t while t_on <= t <= t_off (episode seconds)."""

    start: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    cls: str = "Pedestrian"
    t_on: float = -np.inf
    t_off: float = np.inf


def linear_tracks(walkers: list[Walker], duration_s: float, dt_s: float, params: CrowdParams = CrowdParams()) -> AgentTracks:
    k0 = history_steps_for(dt_s, params)
    n = int(np.ceil(duration_s / dt_s - 1e-9))
    n_future = int(np.ceil(params.future_s / dt_s - 1e-9)) + 1
    t = (np.arange(k0 + n + n_future + 1) - k0) * dt_s
    pos = np.full((len(walkers), len(t), 2), np.nan)
    for i, w in enumerate(walkers):
        on = (t >= w.t_on - 1e-9) & (t <= w.t_off + 1e-9)
        pos[i, on] = np.asarray(w.start) + t[on, None] * np.asarray(w.velocity)
    classes = np.array([w.cls for w in walkers], dtype=str).reshape(-1)
    return AgentTracks(np.arange(len(walkers)) + 100, classes, params.radius_of(classes), pos, k0, dt_s)


@pytest.fixture
def plaza() -> Scene:
    return synthetic_scene(20.0)


@pytest.fixture
def scripted_world():
    """Factory: ``scripted_world(walkers, robot_start=(x, y, θ), goal=..., duration_s=..., dt_s=..., mode=..., scene=...)``."""

    def build(walkers: list[Walker], robot_start=(5.0, 10.0, 0.0), goal=(15.0, 10.0), duration_s: float = 6.0,
              dt_s: float = 0.1, mode: str = "replay", scene: Scene | None = None, robot: RobotLimits = SNAPPY,
              params: CrowdParams = CrowdParams()) -> World:
        scene = scene if scene is not None else synthetic_scene(20.0)
        sc = Scenario(name="scripted", scene_id=scene.scene_id, robot_start=tuple(robot_start), goal=tuple(goal),
                      duration_s=duration_s, dt_s=dt_s, crowd_mode=mode, robot=robot)
        return World(sc, scene, LoggedCrowd(linear_tracks(walkers, duration_s, dt_s, params), mode, params, scene))

    return build


def mask_scene(walkable: np.ndarray, meters_per_pixel: float = 0.05) -> Scene:
    """A Scene from a walkable mask, obstacles derived as load_scene does."""
    from testbed.world.scene import obstacles_from_mask

    polys, mask = obstacles_from_mask(walkable, meters_per_pixel)
    return Scene("masked", meters_per_pixel, mask, polys, None)


@pytest.fixture
def walker() -> type[Walker]:
    """The Walker class (tests import nothing from conftest)."""
    return Walker


@pytest.fixture
def make_mask_scene():
    return mask_scene


@pytest.fixture
def snappy() -> RobotLimits:
    return SNAPPY
