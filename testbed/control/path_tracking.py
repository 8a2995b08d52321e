"""``PathTracking``: the global-path part shared by the MPC and the sampling MPC.

Per episode: the robot-radius-inflated coarse grid and obstacle-boundary points (cached per scene),
one Dijkstra from the goal and the reference path from the start (testbed.control.global_path).
Per step: the carrots, points moving along the path ahead of the robot's projection at
``ref_speed_mps`` (re-extracting the path when the robot is ``reroute_distance_m`` off it).
A subclass provides ``options`` (grid_cell_m, static_margin_m, obstacle_spacing_m,
preferred_clearance_m, reroute_distance_m, ref_speed_mps), ``t_s`` (step times [N]), ``limits`` and a
``_stats`` dict with a ``reroutes`` count.
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

import numpy as np

from testbed.control.global_path import CostGrid, GlobalPlanner, ObstacleIndex, ReferencePath, build_cost_grid, obstacle_points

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

