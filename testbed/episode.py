"""One closed-loop episode: world + forecaster + controller -> EpisodeRecord.

The forecaster is queried every 0.4 s with the last 8 positions (0.4 s apart, NaN-padded)
of the agents near the robot; the controller acts every simulation step with the latest
forecast. With ``latency='measured'`` (or ``'fixed'``) a forecast only reaches the
controller after its compute time, so slow forecasters pay for it as they would on a robot.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from forecaster.api import FORECAST_DT_S, HORIZON_STEPS, Forecaster, ForecasterError, safe_predict
from forecaster.metrics import per_sample_errors
from testbed.control.base import Controller, Forecast
from testbed.record import ContactRecord, EpisodeRecord
from testbed.scenario import Scenario

LATENCY_MODES = ("none", "measured", "fixed")


@dataclass(frozen=True)
class EpisodeConfig:
    """How the loop is closed.

    Attributes:
        forecast_radius_m: agents within this distance of the robot are forecast.
        max_forecast_agents: at most this many (nearest first).
        latency: ``none`` (forecast available at once), ``measured`` (after its measured compute
            time) or ``fixed`` (after ``fixed_latency_s``).
        fixed_latency_s: the delay for ``latency='fixed'``.
        video_path: write an MP4 of the episode here (None: no video).
        timeout_s: wall-clock budget of one episode; past it the episode is recorded as failed
            (checked every step, so a single call that hangs is not interrupted).
    """

    forecast_radius_m: float = 20.0
    max_forecast_agents: int = 20
    latency: str = "none"
    fixed_latency_s: float = 0.0
    video_path: str | None = None
    timeout_s: float | None = None

    def __post_init__(self) -> None:
        if self.latency not in LATENCY_MODES:
            raise ValueError(f"EpisodeConfig.latency must be one of {LATENCY_MODES}, got {self.latency!r}")
        for name, ok, want in (("forecast_radius_m", self.forecast_radius_m > 0, "> 0"),
                               ("max_forecast_agents", self.max_forecast_agents >= 1, ">= 1"),
                               ("fixed_latency_s", self.fixed_latency_s >= 0, ">= 0")):
            if not ok:
                raise ValueError(f"EpisodeConfig.{name} must be {want}, got {getattr(self, name)!r}")
        if self.timeout_s is not None and self.timeout_s <= 0:
            raise ValueError(f"EpisodeConfig.timeout_s must be > 0 or None, got {self.timeout_s}")


class EpisodeTimeout(RuntimeError):
    """The episode ran past its wall-clock budget."""


def episode_key(scenario_file: str, scenario: Scenario, forecaster_name: str, controller_name: str) -> str:
    return f"{Path(scenario_file).stem}/{scenario.name}/{forecaster_name}/{controller_name}/seed{scenario.seed}"


def _forecast_from(pred_traj: np.ndarray, prob: np.ndarray, current: np.ndarray, radius: np.ndarray) -> Forecast:
    traj = np.concatenate([np.repeat(current[:, None, None, :], pred_traj.shape[1], axis=1), pred_traj], axis=2)
    return Forecast(traj, prob, radius, np.ones(len(current), bool), 0.0, FORECAST_DT_S)


def record_base(scenario: Scenario, key: str, meta: dict | None) -> dict:
    """The fields every EpisodeRecord of this scenario carries, ok or failed."""
    return dict(key=key, meta=meta or {}, dt_s=scenario.dt_s, goal=tuple(map(float, scenario.goal)),
                goal_tolerance_m=scenario.goal_tolerance_m, robot_radius_m=scenario.robot.radius_m,
                duration_s=scenario.duration_s)


def run_episode(scenario: Scenario, forecaster: Forecaster, controller: Controller, key: str = "",
                data: str | Path | None = None, config: EpisodeConfig = EpisodeConfig(),
                meta: dict | None = None) -> EpisodeRecord:
    """Run one episode; any failure (forecaster, controller, world) returns a ``failed`` record with its reason."""
    from testbed.crowd import make_world  # the world is heavy; import here keeps `testbed report` light

    base = record_base(scenario, key, meta)
    try:
        world = make_world(scenario, data)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        return EpisodeRecord(status="failed", reason=f"world: {type(exc).__name__}: {exc}", **base)
    log: dict[str, list] = {k: [] for k in ("times_s", "robot", "commands", "clipped", "min_dist_agents_m",
                                             "min_dist_obstacles_m", "controller_ms", "forecaster_ms",
                                             "forecast_min_ade_m", "forecast_min_fde_m", "_to_score")}
    contacts: list[ContactRecord] = []
    open_contacts: dict[tuple[str, int], int] = {}
    frames = []
    renderer = None
    if config.video_path:
        from testbed.render import FrameRenderer

        renderer = FrameRenderer(world.scene)
    try:
        controller.reset(scenario, world.scene)
        ctx = world.scene.context()
        period = max(1, int(round(FORECAST_DT_S / scenario.dt_s)))
        n_steps = int(math.ceil(scenario.duration_s / scenario.dt_s - 1e-9))
        forecast, forecast_ids, pending, issued_at = Forecast.empty(), np.zeros(0, int), None, 0.0
        robot0 = world.robot
        log["times_s"].append(world.time_s)
        log["robot"].append(robot0.as_array().tolist())
        d_ag, d_ob = world.surface_distances()
        log["min_dist_agents_m"].append(d_ag)
        log["min_dist_obstacles_m"].append(d_ob)
        terminated = False
        t_start = time.perf_counter()
        for step in range(n_steps):
            if config.timeout_s is not None and time.perf_counter() - t_start > config.timeout_s:
                raise EpisodeTimeout(f"episode exceeded its wall-clock timeout of {config.timeout_s} s at t={world.time_s:.1f} s")
            now = world.time_s
            if step % period == 0:
                new, new_ids, ms = _issue_forecast(world, forecaster, ctx, config, log)
                log["forecaster_ms"].append(ms)
                delay = {"none": 0.0, "measured": ms / 1000.0, "fixed": config.fixed_latency_s}[config.latency]
                pending = (now + delay, now, new, new_ids)
            if pending is not None and pending[0] <= now + 1e-9:
                _, issued_at, forecast, forecast_ids = pending
                pending = None
            obs = world.control_observation()
            seen = replace(forecast, age_s=now - issued_at).aligned_to(forecast_ids, obs.agent_ids)
            t0 = time.perf_counter()
            v, w = controller.act(obs, seen)
            log["controller_ms"].append((time.perf_counter() - t0) * 1000.0)
            res = world.step(float(v), float(w))
            log["times_s"].append(world.time_s)
            log["robot"].append(world.robot.as_array().tolist())
            log["commands"].append([float(res.v), float(res.omega)])
            log["clipped"].append(bool(res.clipped))
            log["min_dist_agents_m"].append(float(res.min_dist_agents_m))
            log["min_dist_obstacles_m"].append(float(res.min_dist_obstacles_m))
            for ev in res.contact_onsets:
                open_contacts[(ev.kind, int(ev.agent_id))] = len(contacts)
                contacts.append(ContactRecord(float(ev.time_s), ev.kind, int(ev.agent_id), str(ev.agent_class),
                                              float(ev.robot_speed_mps), float(ev.relative_bearing_rad), bool(ev.at_fault)))
            for ev in res.contact_ends:
                i = open_contacts.pop((ev.kind, int(ev.agent_id)), None)
                if i is not None:
                    contacts[i] = replace(contacts[i], end_s=float(ev.time_s))
            _score_due_forecasts(world, log)
            if renderer is not None:
                frames.append(renderer.draw(world, forecast))
            if np.hypot(*(world.robot.position - np.asarray(scenario.goal))) <= scenario.goal_tolerance_m:
                terminated = True
                break
            if scenario.end_on_collision and contacts:
                break
    except (ForecasterError, EpisodeTimeout) as exc:
        return EpisodeRecord(status="failed", reason=str(exc), **base)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return EpisodeRecord(status="failed", reason=f"{type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})", **base)
    log.pop("_to_score")
    stats = getattr(controller, "stats", None)
    fallbacks = int(stats.get("fallbacks", 0)) if isinstance(stats, dict) else 0
    if renderer is not None and frames:
        from testbed.video import write_mp4

        write_mp4(frames, config.video_path, fps=1.0 / scenario.dt_s)
    return EpisodeRecord(status="ok", contacts=contacts, fallback_steps=fallbacks, terminated=terminated,
                         truncated=not terminated, **base, **log)


def _score_due_forecasts(world, log: dict) -> None:
    """Score forecasts whose horizon has just been simulated against what the agents actually did
    (in replay that is the log; in reactive mode it includes their reactions to the robot). Agents
    not present over the whole horizon are skipped; forecasts cut off by the episode end are not scored."""
    horizon = int(round(HORIZON_STEPS * FORECAST_DT_S / world.scenario.dt_s))
    while log["_to_score"] and world.step_index - log["_to_score"][0][0] >= horizon:
        _, ids, traj = log["_to_score"].pop(0)
        actual = world.histories(ids, steps=HORIZON_STEPS, dt_s=FORECAST_DT_S)
        complete = np.isfinite(actual).all(axis=(1, 2))
        if complete.any():
            e = per_sample_errors(traj[complete], actual[complete])
            log["forecast_min_ade_m"].extend(e.min_ade.tolist())
            log["forecast_min_fde_m"].extend(e.min_fde.tolist())


def _issue_forecast(world, forecaster: Forecaster, ctx, config: EpisodeConfig, log: dict) -> tuple[Forecast, np.ndarray, float]:
    """Forecast the agents near the robot; queue it to be scored once its 4.8 s have been simulated.
    Returns the forecast, the agent ids of its rows and the forecaster's wall time (ms)."""
    snap = world.agents_now()
    none = (Forecast.empty(), np.zeros(0, int), 0.0)
    if len(snap.ids) == 0:
        return none
    dist = np.linalg.norm(snap.positions - world.robot.position, axis=1)
    order = np.argsort(dist, kind="stable")
    order = order[dist[order] <= config.forecast_radius_m][: config.max_forecast_agents]
    if order.size == 0:
        return none
    ids = snap.ids[order]
    hist = world.histories(ids)
    if hasattr(forecaster, "set_future"):  # the oracle: hand it the log
        forecaster.set_future(world.logged_future(ids))
    t0 = time.perf_counter()
    pred = safe_predict(forecaster, hist, ctx)
    ms = (time.perf_counter() - t0) * 1000.0
    log["_to_score"].append((world.step_index, ids, pred.trajectories))
    return _forecast_from(pred.trajectories, pred.probabilities, snap.positions[order], snap.radii[order]), ids, ms


def scenario_meta(scenario: Scenario) -> dict:
    d = asdict(scenario)
    d["controller_options"] = [list(kv) for kv in scenario.controller_options]
    return d


def scenario_digest(scenario: Scenario) -> str:
    """Content hash of a scenario: a rerun redoes an episode whose scenario changed under the same key."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(scenario_meta(scenario), sort_keys=True, default=repr).encode()).hexdigest()[:16]
