"""``EpisodeRecord``: everything recorded in one closed-loop episode, as plain JSON-able data.

Metrics are pure functions of this record (testbed/metrics.py), so ``testbed report`` can
recompute every figure offline from ``episodes.jsonl``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ContactRecord:
    """One contact onset. Attributes: time_s, end_s (None while ongoing at the end), kind ('agent'|'obstacle'),
    agent_id (-1 for obstacles), agent_class, robot_speed_mps, relative_bearing_rad, at_fault."""

    time_s: float
    kind: str
    agent_id: int
    agent_class: str
    robot_speed_mps: float
    relative_bearing_rad: float
    at_fault: bool
    end_s: float | None = None


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode.

    Attributes:
        key: unique episode key (scenario file/name, forecaster, controller, seed).
        meta: scenario fields, forecaster and controller names, versions, checkpoint hashes.
        status: ``ok`` or ``failed``; reason: the failure message ('' when ok).
        dt_s, goal, goal_tolerance_m, robot_radius_m, duration_s: episode constants.
        times_s: [T+1] times of the recorded robot states.
        robot: [T+1][5] x, y, θ, v, ω after each step (row 0 = start).
        commands: [T][2] commands applied (after clipping); clipped: [T] bools.
        min_dist_agents_m / min_dist_obstacles_m: [T+1] surface distance to the nearest agent / obstacle.
        contacts: contact onsets.
        controller_ms: [T] wall time of each ``act`` call; fallback_steps: steps where the MPC fell back.
        forecaster_ms: wall time of each forecast; forecast_min_ade_m / forecast_min_fde_m: per forecast-agent
            pair with a complete logged future (K modes, minimised independently).
        terminated: reached the goal; truncated: hit the time limit.
    """

    key: str
    meta: dict[str, Any]
    status: str
    reason: str = ""
    dt_s: float = 0.1
    goal: tuple[float, float] = (0.0, 0.0)
    goal_tolerance_m: float = 0.5
    robot_radius_m: float = 0.3
    duration_s: float = 0.0
    times_s: list[float] = field(default_factory=list)
    robot: list[list[float]] = field(default_factory=list)
    commands: list[list[float]] = field(default_factory=list)
    clipped: list[bool] = field(default_factory=list)
    min_dist_agents_m: list[float] = field(default_factory=list)
    min_dist_obstacles_m: list[float] = field(default_factory=list)
    contacts: list[ContactRecord] = field(default_factory=list)
    controller_ms: list[float] = field(default_factory=list)
    fallback_steps: int = 0
    forecaster_ms: list[float] = field(default_factory=list)
    forecast_min_ade_m: list[float] = field(default_factory=list)
    forecast_min_fde_m: list[float] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def robot_array(self) -> np.ndarray:
        return np.asarray(self.robot, dtype=float).reshape(-1, 5)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        return _finite(d)

    @staticmethod
    def from_json(d: dict[str, Any]) -> "EpisodeRecord":
        d = dict(d)
        d["contacts"] = [ContactRecord(**c) for c in d.get("contacts", [])]
        d["goal"] = tuple(d.get("goal", (0.0, 0.0)))
        for name in ("min_dist_agents_m", "min_dist_obstacles_m"):
            d[name] = [float("inf") if v is None else v for v in d.get(name, [])]
        return EpisodeRecord(**d)


def _finite(obj: Any) -> Any:
    """JSON has no inf/NaN: write them as null (distances read back as inf)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.floating,)):
        return _finite(float(obj))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
