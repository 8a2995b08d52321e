"""``PathTracking``: the global-path part shared by the MPC and the sampling MPC.

Per episode: the robot-radius-inflated coarse grid and obstacle-boundary points (cached per scene),
one Dijkstra from the goal and the reference path from the start (testbed.control.global_path).
Per step: the carrots, points moving along the path ahead of the robot's projection at
``ref_speed_mps`` (re-extracting the path when the robot is ``reroute_distance_m`` off it).

Freezing-robot recovery (``_detour_if_stuck``): a robot that has stood still for ``stuck_s`` away from
its goal is usually wedged between standing agents that its local planner cannot get past (quad_2 in
the 1000-episode headline: 4 oracle episodes stood 13 s beside two people who did not move). It then
plans the global path again from where it stands, with the cells around every nearly standing agent
within ``consider_radius_m`` blocked, and follows that detour.

A subclass provides ``options`` (grid_cell_m, static_margin_m, obstacle_spacing_m,
preferred_clearance_m, reroute_distance_m, ref_speed_mps, stuck_s, consider_radius_m), ``t_s`` (step
times [N]), ``limits`` and a ``_stats`` dict with ``reroutes`` and ``detours`` counts.
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

import numpy as np

from testbed.control.base import ControlObservation
from testbed.control.global_path import CostGrid, GlobalPlanner, ObstacleIndex, ReferencePath, build_cost_grid, obstacle_points

STANDING_MPS = 0.3  # an agent slower than this counts as standing for the detour
STILL_MPS = 0.05  # the robot counts as standing still below this speed

if TYPE_CHECKING:
    from testbed.scenario.spec import Scenario
    from testbed.world.scene import Scene


class PathTracking:
    """Mixin: ``_init_path_tracking()`` in ``__init__``, ``_reset_path(scenario, scene)`` in ``reset``, ``_carrots(xy)`` per step."""

    def _init_path_tracking(self) -> None:
        self.path: ReferencePath | None = None
        self._map_cache: dict[tuple, tuple[CostGrid, ObstacleIndex]] = {}
        self._s_m = 0.0

    def _reset_path(self, scenario: "Scenario", scene: "Scene") -> None:
        o = self.options
        inflate = self.limits.radius_m + o.static_margin_m
        self.goal = np.asarray(scenario.goal, dtype=float)
        self.grid, self.obstacles = self._scene_maps(scene, inflate)
        self.planner = GlobalPlanner(self.grid, self.goal, preferred_clearance_m=max(o.preferred_clearance_m, inflate))
        self.path = self.planner.path_from(np.asarray(scenario.robot_start[:2], float))
        self._s_m = 0.0
        self._still_since: float | None = None

    def _scene_maps(self, scene: "Scene", inflate_m: float) -> tuple[CostGrid, ObstacleIndex]:
        """The cost grid and obstacle points of a scene, cached per controller: a sweep runs many
        episodes per scene, and these (a distance transform of the full-resolution mask) were
        most of each reset (median reset 133 ms before this cache, measured on little_0 and quad_1)."""
        o = self.options
        key = (scene.scene_id, scene.walkable.shape, scene.meters_per_pixel, hashlib.sha1(scene.walkable.tobytes()).hexdigest(),
               o.grid_cell_m, inflate_m, o.obstacle_spacing_m)
        if key not in self._map_cache:
            if len(self._map_cache) >= 16:
                self._map_cache.pop(next(iter(self._map_cache)))
            self._map_cache[key] = (build_cost_grid(scene, o.grid_cell_m, inflate_m),
                                    ObstacleIndex(obstacle_points(scene, o.obstacle_spacing_m)))
        return self._map_cache[key]

    def _detour_if_stuck(self, observation: ControlObservation) -> bool:
        """Plan around the standing agents after ``stuck_s`` standing still (see the module docstring);
        True when the path was replaced."""
        o, robot, now = self.options, np.asarray(observation.robot, float), float(observation.time_s)
        if abs(robot[3]) >= STILL_MPS or np.linalg.norm(robot[:2] - self.goal) <= 1.0:
            self._still_since = None
            return False
        if self._still_since is None:
            self._still_since = now
        if now - self._still_since < o.stuck_s:
            return False
        self._still_since = now  # at most one detour per stuck_s
        pos = np.asarray(observation.agent_positions, float).reshape(-1, 2)
        speed = np.linalg.norm(np.nan_to_num(np.asarray(observation.agent_velocities, float).reshape(-1, 2)), axis=1)
        radius = np.nan_to_num(np.asarray(observation.agent_radius_m, float).ravel(), nan=0.3)
        near = np.isfinite(pos).all(axis=1) & (speed < STANDING_MPS)
        near &= np.linalg.norm(np.nan_to_num(pos, nan=1e9) - robot[:2], axis=1) <= o.consider_radius_m
        if not near.any():
            return False
        g = self.grid
        h, w = g.shape
        free = g.free.copy()
        for p, r in zip(pos[near], radius[near]):  # block each agent's disc, in the window of cells around it
            block = r + g.inflate_m + o.safety_margin_m
            (r0, c0), (r1, c1) = g.cell_of(p - block), g.cell_of(p + block)
            rows, cols = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
            free[r0 : r1 + 1, c0 : c1 + 1] &= np.linalg.norm(g.centre(rows, cols) - p, axis=-1) > block
        planner = GlobalPlanner(CostGrid(g.cell_m, g.clearance_m, free, g.inflate_m), self.goal,
                                preferred_clearance_m=max(o.preferred_clearance_m, g.inflate_m))
        detour = planner.path_from(robot[:2])
        if not detour.found:
            return False
        self.path, self._s_m = detour, 0.0
        self._stats["detours"] += 1
        return True

    def _carrots(self, xy: np.ndarray) -> np.ndarray:
        """Arc lengths [N] of the carrots: moving along the reference path ahead of the robot's projection."""
        o = self.options
        s, dist = self.path.project(xy, self._s_m)
        if dist > o.reroute_distance_m:  # far off the path: re-extract it from here (Dijkstra field is reused)
            self.path = self.planner.path_from(xy)
            self._stats["reroutes"] += 1
            s, dist = 0.0, 0.0
        self._s_m = s
        speed = min(o.ref_speed_mps, self.limits.v_max_mps)
        return np.minimum(s + speed * self.t_s, self.path.length_m)

