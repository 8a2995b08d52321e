"""``straight``: drive at the goal, stop when something is close — the sanity baseline."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from testbed.control.base import ControlObservation, ControllerStats, Forecast
from testbed.options import check_ranges, from_options
from testbed.scenario.spec import RobotLimits

if TYPE_CHECKING:
    from testbed.scenario.spec import Scenario
    from testbed.world.scene import Scene


@dataclass(frozen=True)
class StraightOptions:
    """Options of :class:`StraightController`.

    Attributes:
        speed_mps: cruise speed (clipped to the robot's v_max).
        stop_radius_m: stop while an agent's surface (radii subtracted) is closer than this,
            or while the ground this far ahead of the robot's front is not walkable.
        heading_gain: ω = gain × heading error (clipped to ω_max); forward speed is scaled by
            max(0, cos(heading error)) so the robot turns on the spot first.
        slow_radius_m: linear slow-down within this distance of the goal.
    """

    speed_mps: float = 1.0
    stop_radius_m: float = 0.5
    heading_gain: float = 2.0
    slow_radius_m: float = 1.0

    def __post_init__(self) -> None:
        # field -> (lo, hi, lo_open)
        check_ranges(self, {"speed_mps": (0.0, 5.0, True), "stop_radius_m": (0.0, 10.0, False),
                            "heading_gain": (0.0, 20.0, True), "slow_radius_m": (0.0, 10.0, True)})

    @classmethod
    def from_dict(cls, options: dict[str, Any]) -> "StraightOptions":
        return from_options(cls, options, "straight")


class StraightController:
    """Turn towards the goal and drive; brake to a stop while an agent or a wall is within ``stop_radius_m``."""

    name = "straight"

    def __init__(self, options: StraightOptions | None = None, **overrides: Any):
        self.options = StraightOptions.from_dict({**_fields(options or StraightOptions()), **overrides})
        self.limits = RobotLimits()
        self.scene: "Scene | None" = None
        self.stats: dict[str, Any] = {"steps": 0, "stops": 0}

    def reset(self, scenario: "Scenario", scene: "Scene") -> None:
        self.limits = scenario.robot
        self.scene = scene
        self.stats = {"steps": 0, "stops": 0}

    def episode_stats(self) -> ControllerStats:
        """Counts since the last reset (the ReportsStats protocol); it never fails, so no fallbacks."""
        return ControllerStats(steps=self.stats["steps"])

    def act(self, observation: ControlObservation, forecast: Forecast) -> tuple[float, float]:
        o, lim = self.options, self.limits
        x, y, th = (float(v) for v in observation.robot[:3])
        to_goal = np.asarray(observation.goal, float) - (x, y)
        dist = float(np.hypot(*to_goal))
        err = float(np.arctan2(np.sin(np.arctan2(to_goal[1], to_goal[0]) - th), np.cos(np.arctan2(to_goal[1], to_goal[0]) - th)))
        omega = float(np.clip(o.heading_gain * err, -lim.omega_max_radps, lim.omega_max_radps))
        v = min(o.speed_mps, lim.v_max_mps) * max(0.0, np.cos(err)) * min(1.0, dist / o.slow_radius_m)
        self.stats["steps"] += 1
        if self._blocked(observation, np.array([x, y]), th):
            self.stats["stops"] += 1
            v = 0.0
        return float(max(v, lim.v_min_mps)), omega

    def _blocked(self, observation: ControlObservation, xy: np.ndarray, th: float) -> bool:
        pos = np.asarray(observation.agent_positions, float).reshape(-1, 2)
        radius = np.asarray(observation.agent_radius_m, float).ravel()
        ok = np.isfinite(pos).all(axis=1)
        if ok.any():
            surface = np.linalg.norm(pos[ok] - xy[None], axis=1) - radius[ok] - self.limits.radius_m
            if (surface < self.options.stop_radius_m).any():
                return True
        if self.scene is not None:
            ahead = xy + (self.limits.radius_m + self.options.stop_radius_m) * np.array([np.cos(th), np.sin(th)])
            if not bool(self.scene.is_walkable(ahead)):
                return True
        return False


def _fields(options: StraightOptions) -> dict[str, Any]:
    return {f.name: getattr(options, f.name) for f in fields(options)}
