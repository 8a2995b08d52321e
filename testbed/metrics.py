"""Closed-loop metrics (DESIGN.md): pure functions ``EpisodeRecord -> float`` in a registry, and
aggregation over episodes as mean with a 95% bootstrap confidence interval."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from testbed.record import EpisodeRecord

INTRUSION_DISTANCE_M = 0.5   # personal-space threshold (Francis et al. 2023)
FREEZE_SPEED_MPS = 0.05


def _distance_to_goal(rec: EpisodeRecord) -> np.ndarray:
    r = rec.robot_array()
    return np.linalg.norm(r[:, :2] - np.asarray(rec.goal), axis=1)


def goal_step(rec: EpisodeRecord) -> int | None:
    """Index of the first recorded state within goal tolerance, or None."""
    hit = np.nonzero(_distance_to_goal(rec) <= rec.goal_tolerance_m)[0]
    return int(hit[0]) if hit.size else None


def agent_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "agent" for c in rec.contacts))


def obstacle_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "obstacle" for c in rec.contacts))


def at_fault_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "agent" and c.at_fault for c in rec.contacts))


def collision(rec: EpisodeRecord) -> float:
    """1 if the robot touched an agent or a static obstacle at any step."""
    return float(len(rec.contacts) > 0)


def at_fault(rec: EpisodeRecord) -> float:
    """1 if any agent contact was at fault (robot faster than 0.1 m/s, moving towards the agent at onset)."""
    return float(at_fault_collisions(rec) > 0)


def success(rec: EpisodeRecord) -> float:
    """Reached the goal before the time limit with no at-fault collision (and no obstacle contact)."""
    return float(goal_step(rec) is not None and at_fault(rec) == 0 and obstacle_collisions(rec) == 0)


def timeout(rec: EpisodeRecord) -> float:
    return float(goal_step(rec) is None)


def min_distance(rec: EpisodeRecord) -> float:
    """Smallest surface distance to any agent (radii subtracted; negative = overlap)."""
    d = np.asarray(rec.min_dist_agents_m, dtype=float)
    return float(d.min()) if d.size else float("inf")


def intrusion_time(rec: EpisodeRecord) -> float:
    """Fraction of time with surface distance to an agent below 0.5 m."""
    d = np.asarray(rec.min_dist_agents_m, dtype=float)
    return float((d < INTRUSION_DISTANCE_M).mean()) if d.size else 0.0


def time_to_goal(rec: EpisodeRecord) -> float:
    """Seconds to reach the goal, successful episodes only (NaN otherwise)."""
    return float(rec.times_s[goal_step(rec)] - rec.times_s[0]) if success(rec) else float("nan")


def path_length(rec: EpisodeRecord) -> float:
    r = rec.robot_array()
    end = goal_step(rec)
    r = r[: (end + 1) if end is not None else len(r)]
    return float(np.linalg.norm(np.diff(r[:, :2], axis=0), axis=1).sum())


def path_ratio(rec: EpisodeRecord) -> float:
    """Path length to the goal over the straight-line distance from the start to the goal's tolerance
    circle (so a straight drive scores 1, not 1 − tolerance/distance); NaN if the goal was not reached."""
    if goal_step(rec) is None:
        return float("nan")
    r = rec.robot_array()
    straight = float(np.linalg.norm(np.asarray(rec.goal) - r[0, :2])) - rec.goal_tolerance_m
    return path_length(rec) / max(straight, 1e-9)


def mean_abs_jerk(rec: EpisodeRecord) -> float:
    """Mean |d³s/dt³| of the robot's linear motion (m/s³), from the recorded speeds."""
    v = rec.robot_array()[:, 3]
    if len(v) < 3:
        return 0.0
    return float(np.abs(np.diff(v, n=2)).mean() / rec.dt_s**2)


def freeze_time(rec: EpisodeRecord) -> float:
    """Seconds with speed < 0.05 m/s while away from the goal."""
    r = rec.robot_array()[1:]
    away = _distance_to_goal(rec)[1:] > rec.goal_tolerance_m
    return float(((np.abs(r[:, 3]) < FREEZE_SPEED_MPS) & away).sum() * rec.dt_s)


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def controller_p50_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.controller_ms, 50)


def controller_p95_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.controller_ms, 95)


def controller_max_ms(rec: EpisodeRecord) -> float:
    return float(max(rec.controller_ms)) if rec.controller_ms else float("nan")


def fallback_rate(rec: EpisodeRecord) -> float:
    return rec.fallback_steps / max(len(rec.commands), 1)


def forecaster_p50_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.forecaster_ms, 50)


def forecaster_p95_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.forecaster_ms, 95)


def episode_min_ade_m(rec: EpisodeRecord) -> float:
    """In-episode minADE (m) of the forecasts against the logged futures (agents with a complete future)."""
    return float(np.mean(rec.forecast_min_ade_m)) if rec.forecast_min_ade_m else float("nan")


def episode_min_fde_m(rec: EpisodeRecord) -> float:
    return float(np.mean(rec.forecast_min_fde_m)) if rec.forecast_min_fde_m else float("nan")


METRICS: dict[str, Callable[[EpisodeRecord], float]] = {
    "success": success,
    "collision": collision,
    "at_fault": at_fault,
    "agent_collisions": agent_collisions,
    "at_fault_collisions": at_fault_collisions,
    "obstacle_collisions": obstacle_collisions,
    "timeout": timeout,
    "min_distance_m": min_distance,
    "intrusion_time": intrusion_time,
    "time_to_goal_s": time_to_goal,
    "path_ratio": path_ratio,
    "mean_abs_jerk": mean_abs_jerk,
    "freeze_time_s": freeze_time,
    "controller_p50_ms": controller_p50_ms,
    "controller_p95_ms": controller_p95_ms,
    "controller_max_ms": controller_max_ms,
    "fallback_rate": fallback_rate,
    "forecaster_p50_ms": forecaster_p50_ms,
    "forecaster_p95_ms": forecaster_p95_ms,
    "episode_min_ade_m": episode_min_ade_m,
    "episode_min_fde_m": episode_min_fde_m,
}


def episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """Every registered metric of one (successfully run) episode."""
    return {name: fn(rec) for name, fn in METRICS.items()}


@dataclass(frozen=True)
class Aggregate:
    """Mean over the episodes where the metric is defined, with a 95% bootstrap CI. Attributes: mean, lo, hi, n."""

    mean: float
    lo: float
    hi: float
    n: int


def bootstrap_ci(values: np.ndarray, resamples: int = 2000, seed: int = 0, level: float = 0.95) -> Aggregate:
    """Percentile bootstrap of the mean (vectorised); NaNs (undefined for that episode) are dropped."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Aggregate(float("nan"), float("nan"), float("nan"), 0)
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    a = (1 - level) / 2
    return Aggregate(float(v.mean()), float(np.quantile(means, a)), float(np.quantile(means, 1 - a)), int(v.size))


def aggregate(records: list[EpisodeRecord]) -> dict[str, Aggregate]:
    """Aggregate every metric over the ok episodes."""
    rows = [episode_metrics(r) for r in records if r.ok]
    return {name: bootstrap_ci(np.array([row[name] for row in rows])) for name in METRICS}


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (average ranks for ties); NaN with fewer than 3 finite pairs."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return float("nan")
    return float(spearmanr(x[ok], y[ok]).statistic)
