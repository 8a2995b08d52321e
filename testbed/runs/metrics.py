"""Closed-loop metrics (DESIGN.md): pure functions ``EpisodeRecord -> float`` in a self-describing
registry, and aggregation over episodes as mean with a 95% bootstrap confidence interval.

A new metric is one decorated function in this file: ``@metric(title, fmt, rate=..., table=...)``.
The report's table, CSV and plots come from the registry (``METRICS``), and the paired comparison
uses ``rate`` to choose McNemar (0/1 outcomes) or a paired bootstrap of the mean difference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from testbed.runs.record import EpisodeRecord, load_arrays, once_per_record

INTRUSION_DISTANCE_M = 0.5   # personal-space threshold (Francis et al. 2023)
FREEZE_SPEED_MPS = 0.05
TTC_CAP_S = 10.0             # min TTC is capped here (never on a collision course within 10 s counts as 10 s)


@dataclass(frozen=True)
class Metric:
    """A registered episode metric.

    Attributes:
        name: key in summaries and CSVs; fn: ``EpisodeRecord -> float`` (NaN where undefined for the episode).
        title: column title; fmt: format of its value.
        rate: a 0/1 outcome per episode (its mean is a rate; paired comparison by McNemar).
        table: shown in the side-by-side table; ci: the table shows its 95% CI.
        higher_is_better: the direction for "worst first" orderings and plain-language verdicts (None: neither).
        aggregate: how episodes combine: ``mean`` over the episodes where it is defined.
    """

    name: str
    fn: Callable[[EpisodeRecord], float]
    title: str
    fmt: str = "{:.2f}"
    rate: bool = False
    table: bool = False
    ci: bool = False
    higher_is_better: bool | None = None
    aggregate: str = "mean"

    def __call__(self, rec: EpisodeRecord) -> float:
        return self.fn(rec)


METRICS: dict[str, Metric] = {}


def metric(name: str, title: str, fmt: str = "{:.2f}", rate: bool = False, table: bool = False, ci: bool = False,
           higher_is_better: bool | None = None):
    """Register ``fn`` under ``name`` (the order of registration is the order of the table's columns)."""

    def wrap(fn: Callable[[EpisodeRecord], float]) -> Callable[[EpisodeRecord], float]:
        METRICS[name] = Metric(name, fn, title, fmt, rate, table, ci, higher_is_better)
        return fn

    return wrap


def _distance_to_goal(rec: EpisodeRecord) -> np.ndarray:
    r = rec.robot_array()
    return np.linalg.norm(r[:, :2] - np.asarray(rec.goal), axis=1)


def goal_step(rec: EpisodeRecord) -> int | None:
    """Index of the first recorded state within goal tolerance, or None."""
    hit = np.nonzero(_distance_to_goal(rec) <= rec.goal_tolerance_m)[0]
    return int(hit[0]) if hit.size else None


@metric("agent_collisions", "agent contacts", "{:.2f}", higher_is_better=False)
def agent_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "agent" for c in rec.contacts))


@metric("obstacle_collisions", "obstacle contacts", "{:.2f}", higher_is_better=False)
def obstacle_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "obstacle" for c in rec.contacts))


@metric("at_fault_collisions", "at-fault contacts", "{:.2f}", higher_is_better=False)
def at_fault_collisions(rec: EpisodeRecord) -> float:
    return float(sum(c.kind == "agent" and c.at_fault for c in rec.contacts))


@metric("success", "success", rate=True, table=True, ci=True, higher_is_better=True)
def success(rec: EpisodeRecord) -> float:
    """Reached the goal before the time limit with no at-fault collision (and no obstacle contact)."""
    return float(goal_step(rec) is not None and at_fault(rec) == 0 and obstacle_collisions(rec) == 0)


@metric("collision", "collision", rate=True, table=True, ci=True, higher_is_better=False)
def collision(rec: EpisodeRecord) -> float:
    """1 if the robot touched an agent or a static obstacle at any step."""
    return float(len(rec.contacts) > 0)


@metric("at_fault", "at-fault", rate=True, table=True, ci=True, higher_is_better=False)
def at_fault(rec: EpisodeRecord) -> float:
    """1 if any agent contact was at fault (robot faster than 0.1 m/s, moving towards the agent at onset)."""
    return float(at_fault_collisions(rec) > 0)


@metric("timeout", "timeout", rate=True, higher_is_better=False)
def timeout(rec: EpisodeRecord) -> float:
    return float(goal_step(rec) is None)


@metric("min_distance_m", "min dist m", table=True, ci=True, higher_is_better=True)
def min_distance(rec: EpisodeRecord) -> float:
    """Smallest surface distance to any agent (radii subtracted; negative = overlap)."""
    d = np.asarray(rec.min_dist_agents_m, dtype=float)
    return float(d.min()) if d.size else float("inf")


@metric("min_ttc_s", "min TTC s", "{:.1f}", table=True, higher_is_better=True)
def min_ttc(rec: EpisodeRecord) -> float:
    """Minimum over the episode of the constant-velocity time-to-collision between the robot and any
    recorded agent (within 20 m), capped at ``TTC_CAP_S``; 0 while overlapping. Agent velocities are the
    recorded positions' finite differences over one step; the robot's is v·(cos θ, sin θ) of its state."""
    try:
        arr = load_arrays(rec)
    except FileNotFoundError:  # a record written before agents were recorded
        return float("nan")
    xy = arr["agent_xy"].astype(float)  # [T+1, A, 2]
    if xy.shape[1] == 0 or xy.shape[0] < 2:
        return TTC_CAP_S
    robot = rec.robot_array()[1:]
    p_rel = xy[1:] - robot[:, None, :2]
    v_agent = (xy[1:] - xy[:-1]) / rec.dt_s
    v_robot = robot[:, 3:4] * np.stack([np.cos(robot[:, 2]), np.sin(robot[:, 2])], axis=1)
    v_rel = v_agent - v_robot[:, None, :]
    reach = arr["agent_radius_m"].astype(float)[None, :] + rec.robot_radius_m
    ttc = time_to_collision(p_rel, v_rel, reach)
    ttc = ttc[np.isfinite(p_rel).all(-1) & np.isfinite(v_rel).all(-1)]
    return float(min(ttc.min(initial=np.inf), TTC_CAP_S))


def time_to_collision(p: np.ndarray, v: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Smallest τ ≥ 0 with |p + v τ| = reach for relative positions p [..., 2] and velocities v [..., 2]
    (0 when already within reach, inf when the discs never meet at constant velocity)."""
    a = (v * v).sum(-1)
    b = 2.0 * (p * v).sum(-1)
    c = (p * p).sum(-1) - reach**2
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    out = np.where((disc >= 0) & (a > 0) & (tau >= 0), tau, np.inf)
    return np.where(c <= 0, 0.0, out)


@metric("intrusion_time", "intrusion", "{:.3f}", table=True, higher_is_better=False)
def intrusion_time(rec: EpisodeRecord) -> float:
    """Fraction of time with surface distance to an agent below 0.5 m."""
    d = np.asarray(rec.min_dist_agents_m, dtype=float)
    return float((d < INTRUSION_DISTANCE_M).mean()) if d.size else 0.0


@metric("time_to_goal_s", "time to goal s", "{:.1f}", table=True, higher_is_better=False)
def time_to_goal(rec: EpisodeRecord) -> float:
    """Seconds to reach the goal, successful episodes only (NaN otherwise)."""
    return float(rec.times_s[goal_step(rec)] - rec.times_s[0]) if success(rec) else float("nan")


def path_length(rec: EpisodeRecord) -> float:
    r = rec.robot_array()
    end = goal_step(rec)
    r = r[: (end + 1) if end is not None else len(r)]
    return float(np.linalg.norm(np.diff(r[:, :2], axis=0), axis=1).sum())


@metric("path_ratio", "path ratio", table=True, higher_is_better=False)
def path_ratio(rec: EpisodeRecord) -> float:
    """Path length to the goal over the straight-line distance from the start to the goal's tolerance
    circle (so a straight drive scores 1, not 1 − tolerance/distance); NaN if the goal was not reached."""
    if goal_step(rec) is None:
        return float("nan")
    r = rec.robot_array()
    straight = float(np.linalg.norm(np.asarray(rec.goal) - r[0, :2])) - rec.goal_tolerance_m
    return path_length(rec) / max(straight, 1e-9)


@metric("detour_m", "detour m", table=True, higher_is_better=False)
def detour(rec: EpisodeRecord) -> float:
    """Metres driven that did not bring the robot closer to its goal: path length (to the goal, or the whole episode)
    less the distance gained. Unlike ``path_ratio`` it counts the episodes that never arrive, such as a robot carried
    along beside an agent walking its way (docs/history/issue13.md, "Session 13"); 0 for a straight drive at the goal."""
    dist = _distance_to_goal(rec)
    end = goal_step(rec)
    last = end if end is not None else len(dist) - 1
    return max(0.0, path_length(rec) - float(dist[0] - dist[last]))


@metric("mean_abs_jerk", "jerk m/s³", table=True, higher_is_better=False)
def mean_abs_jerk(rec: EpisodeRecord) -> float:
    """Mean |d³s/dt³| of the robot's linear motion (m/s³), from the recorded speeds."""
    v = rec.robot_array()[:, 3]
    if len(v) < 3:
        return 0.0
    return float(np.abs(np.diff(v, n=2)).mean() / rec.dt_s**2)


@metric("freeze_time_s", "freeze s", "{:.1f}", table=True, higher_is_better=False)
def freeze_time(rec: EpisodeRecord) -> float:
    """Seconds with speed < 0.05 m/s while away from the goal."""
    r = rec.robot_array()[1:]
    away = _distance_to_goal(rec)[1:] > rec.goal_tolerance_m
    return float(((np.abs(r[:, 3]) < FREEZE_SPEED_MPS) & away).sum() * rec.dt_s)


@metric("mean_speed_mps", "mean speed m/s", higher_is_better=True)
def mean_speed(rec: EpisodeRecord) -> float:
    """Mean robot speed while away from the goal (stops included): two planners with the same stops and fallbacks
    can still differ in how briskly they drive, which decides timeouts on a fixed-length crossing."""
    r = rec.robot_array()[1:]
    away = _distance_to_goal(rec)[1:] > rec.goal_tolerance_m
    return float(np.abs(r[away, 3]).mean()) if away.any() else float("nan")


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


@metric("forecaster_p50_ms", "fc p50 ms", table=True)
def forecaster_p50_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.forecaster_ms, 50)


@metric("controller_p50_ms", "ctrl p50 ms", "{:.1f}", table=True)
def controller_p50_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.controller_ms, 50)


@metric("controller_p95_ms", "ctrl p95 ms", "{:.1f}", table=True)
def controller_p95_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.controller_ms, 95)


@metric("controller_max_ms", "ctrl max ms", "{:.1f}")
def controller_max_ms(rec: EpisodeRecord) -> float:
    return float(max(rec.controller_ms)) if rec.controller_ms else float("nan")


@metric("fallback_rate", "fallback rate", "{:.3f}", higher_is_better=False)
def fallback_rate(rec: EpisodeRecord) -> float:
    return rec.fallback_steps / max(len(rec.commands), 1)


@metric("forecaster_p95_ms", "fc p95 ms")
def forecaster_p95_ms(rec: EpisodeRecord) -> float:
    return _pct(rec.forecaster_ms, 95)


def _mean_or_nan(values: list[float]) -> float:
    """Mean of an episode's per-forecast-row errors; NaN where none was scored."""
    return float(np.mean(values)) if values else float("nan")


@metric("episode_min_ade_m", "episode minADE m", higher_is_better=False)
def episode_min_ade_m(rec: EpisodeRecord) -> float:
    """In-episode minADE (m) of the forecasts against the logged futures (agents with a complete future)."""
    return _mean_or_nan(rec.forecast_min_ade_m)


@metric("episode_min_fde_m", "episode minFDE m", higher_is_better=False)
def episode_min_fde_m(rec: EpisodeRecord) -> float:
    return _mean_or_nan(rec.forecast_min_fde_m)


@metric("shadow_min_ade_m", "shadow minADE m", higher_is_better=False)
def shadow_min_ade_m(rec: EpisodeRecord) -> float:
    """The shadow forecaster's in-episode minADE on the very forecasts this episode scored (NaN without one)."""
    return _mean_or_nan(rec.shadow_min_ade_m)


@metric("shadow_min_fde_m", "shadow minFDE m", higher_is_better=False)
def shadow_min_fde_m(rec: EpisodeRecord) -> float:
    return _mean_or_nan(rec.shadow_min_fde_m)


@metric("min_ade_vs_shadow_m", "minADE − shadow m", "{:+.3f}", higher_is_better=False)
def min_ade_vs_shadow_m(rec: EpisodeRecord) -> float:
    """Paired in-episode accuracy: mean over the same forecast rows of (minADE − the shadow's); negative: more
    accurate than the shadow on the agents this robot met. Free of the confound of the unpaired episode
    minADE, where each forecaster's robot drives elsewhere and meets other agents."""
    if not rec.shadow_min_ade_m:
        return float("nan")
    return float(np.mean(np.subtract(rec.forecast_min_ade_m, rec.shadow_min_ade_m)))


def episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """Every registered metric of one (successfully run) episode."""
    return {name: m.fn(rec) for name, m in METRICS.items()}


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


def aggregate(records: list[EpisodeRecord], cache: dict[str, dict[str, float]] | None = None) -> dict[str, Aggregate]:
    """Aggregate every metric over the ok episodes (``cache``: key -> episode_metrics, to compute each once)."""
    rows = [cache[r.key] if cache is not None and r.key in cache else episode_metrics(r) for r in records if r.ok]
    return {name: bootstrap_ci(np.array([row[name] for row in rows])) for name in METRICS}


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (average ranks for ties); NaN with fewer than 3 finite pairs."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return float("nan")
    return float(spearmanr(x[ok], y[ok]).statistic)


# ----- encounters (issue 12; the rule is in testbed/runs/encounters.py) -----------------------------------
@metric("encounters", "encounters", "{:.1f}")
def encounter_count(rec: EpisodeRecord) -> float:
    """Agents the nominal straight-line path meets within 1 m (testbed/runs/encounters.py)."""
    from testbed.runs.encounters import encounters

    return float(len(encounters(rec)))


# ---------------------------------------------------------------- contact forensics (issue 13)
_VERDICTS: dict[int, list] = {}  # id(record) -> its forensics, dropped when the record is collected


def _verdicts(rec: EpisodeRecord) -> list | None:
    """The record's contact forensics (computed once for the metrics below), or None without sidecar arrays."""
    from testbed.runs.forensics import classify_contacts

    if not any(c.kind == "agent" and c.at_fault for c in rec.contacts):
        return []
    try:
        return once_per_record(_VERDICTS, rec, classify_contacts)
    except FileNotFoundError:  # a record written before agents were recorded
        return None


def _count(rec: EpisodeRecord, keep: Callable) -> float:
    verdicts = _verdicts(rec)
    return float("nan") if verdicts is None else float(sum(bool(keep(f)) for f in verdicts))


def _any(n: float) -> float:
    return float(n > 0) if np.isfinite(n) else n


@metric("avoidable_at_fault_collisions", "avoidable at-fault contacts", "{:.2f}", higher_is_better=False)
def avoidable_at_fault_collisions(rec: EpisodeRecord) -> float:
    """At-fault agent contacts that an evasive manoeuvre from first sight would have avoided (testbed.runs.forensics)."""
    return _count(rec, lambda f: f.avoidable)


@metric("avoidable_at_fault", "avoidable at-fault", rate=True, table=True, ci=True, higher_is_better=False)
def avoidable_at_fault(rec: EpisodeRecord) -> float:
    """1 if any at-fault contact was avoidable by a robot within its limits (passive safety; testbed.runs.forensics)."""
    return _any(_count(rec, lambda f: f.avoidable))


@metric("foreseen_at_fault", "foreseen avoidable at-fault", rate=True, table=True, higher_is_better=False)
def foreseen_at_fault(rec: EpisodeRecord) -> float:
    """1 if an avoidable at-fault contact was shown by the forecast the controller held at its last chance: the
    controller's failure (forensics rule 5; ``unforeseen_at_fault`` counts the others)."""
    return _any(_count(rec, lambda f: f.foreseen))


@metric("unforeseen_at_fault", "unforeseen avoidable at-fault", rate=True, higher_is_better=False)
def unforeseen_at_fault(rec: EpisodeRecord) -> float:
    """1 if an avoidable at-fault contact was not shown by the recorded modes of the forecast held at the last
    chance: the forecast's failure (forensics rule 5)."""
    return _any(_count(rec, lambda f: f.avoidable and not f.foreseen))


# ---------------------------------------------------------------- timeout forensics (testbed/runs/arrival.py)
@metric("avoidable_timeout", "avoidable timeout", rate=True, table=True, higher_is_better=False)
def avoidable_timeout(rec: EpisodeRecord) -> float:
    """1 if the robot timed out where a wait-and-go robot on the straight start-goal line, within the same limits and
    knowing the logged crowd, would have arrived with no contact while moving (testbed.runs.arrival)."""
    from testbed.runs.arrival import line_robot_arrives

    if not timeout(rec):
        return 0.0
    try:
        return float(line_robot_arrives(rec))
    except FileNotFoundError:  # a record written before agents were recorded
        return float("nan")
