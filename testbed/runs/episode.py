"""The one episode core: world + forecaster + controller, closed every simulation step.

``Episode`` is the loop's body, used by everything that closes the loop — ``run_episode`` (the
sweep, the CLI, ``testbed bench``), the gymnasium env (which passes the agent's action as the
command), the renderer's example and the controllers' analytic cases. Each ``step``:

1. every 0.4 s, forecast the agents near the robot (``ForecastSchedule``; the oracle alone gets the log);
2. the controller (or the caller's command) acts on the newest usable forecast, aged and aligned to
   the observation's slots;
3. ``World.step`` applies the command, moves the crowd, finds contacts and writes the recorder;
4. forecasts whose 4.8 s have now been simulated are scored against what the agents actually did.

The episode ends when the robot reaches the goal (``World.reached_goal``, the one definition), at
the time limit, or at the first contact with ``scenario.end_on_collision``.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from forecaster.api import Forecaster, ForecasterError, LoggedFutureForecaster, at_forecast_steps
from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from forecaster.metrics import per_sample_errors
from testbed.control.base import ControlObservation, Controller, Forecast, ReportsPlan, ReportsStats
from testbed.runs.record import EpisodeRecord
from testbed.runs.schedule import LATENCY_MODES, ForecastSchedule, forecast_agents
from testbed.scenario.spec import Scenario
from testbed.world.physics import StepResult, World
from testbed.world.recorder import RecorderConfig
from testbed.world.sources import make_world


@dataclass(frozen=True)
class EpisodeConfig:
    """How the loop is closed.

    Attributes:
        forecast_radius_m: agents within this distance of the robot are forecast.
        max_forecast_agents: at most this many (nearest first).
        latency: ``none`` (forecast available at once), ``measured`` (after its measured compute
            time) or ``fixed`` (after ``fixed_latency_s``).
        fixed_latency_s: the delay for ``latency='fixed'``.
        timeout_s: wall-clock budget of one episode; past it the episode is recorded as failed
            (checked every step, so a single call that hangs is not interrupted).
        recorder: what the record keeps besides the robot (nearby agents' radius, forecast modes, plans).
        shadow_forecaster: a forecaster (name or ``package.module:Class``) that predicts the very agents of
            every forecast from the same histories, scored beside it but never seen by the controller: a
            paired in-episode accuracy comparison on one robot path (None: none). It does not change the
            episode, so it is not part of ``digest_fields``.
    """

    forecast_radius_m: float = 20.0
    max_forecast_agents: int = 20
    latency: str = "none"
    fixed_latency_s: float = 0.0
    timeout_s: float | None = None
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    shadow_forecaster: str | None = None

    def __post_init__(self) -> None:
        if self.latency not in LATENCY_MODES:
            raise ValueError(f"EpisodeConfig.latency must be one of {LATENCY_MODES}, got {self.latency!r}")
        for name, ok, want in (("forecast_radius_m", self.forecast_radius_m > 0, "> 0"),
                               ("max_forecast_agents", self.max_forecast_agents >= 1, ">= 1"),
                               ("fixed_latency_s", self.fixed_latency_s >= 0, ">= 0")):
            if not ok:
                raise ValueError(f"EpisodeConfig.{name} must be {want}, got {getattr(self, name)!r}")
        if self.timeout_s is not None and not (self.timeout_s > 0 and math.isfinite(self.timeout_s)):
            raise ValueError(f"EpisodeConfig.timeout_s must be a finite number > 0 or None, got {self.timeout_s}")

    def digest_fields(self) -> dict:
        """The settings that change an episode's outcome (part of what a rerun compares)."""
        return {"forecast_radius_m": self.forecast_radius_m, "max_forecast_agents": self.max_forecast_agents,
                "latency": self.latency, "fixed_latency_s": self.fixed_latency_s, "timeout_s": self.timeout_s}


class EpisodeTimeout(RuntimeError):
    """The episode ran past its wall-clock budget."""


class Episode:
    """One episode, stepped by its caller. ``controller`` None: the caller passes every command."""

    def __init__(self, scenario: Scenario, forecaster: Forecaster | None, controller: Controller | None,
                 data: str | Path | None = None, config: EpisodeConfig = EpisodeConfig(), world: World | None = None,
                 shadow: Forecaster | None = None) -> None:
        """``shadow``: a forecaster scored beside ``forecaster`` (see EpisodeConfig); when None, the one
        ``config.shadow_forecaster`` names is loaded, so a config asking for a shadow always gets one."""
        self.scenario, self.forecaster, self.controller, self.config = scenario, forecaster, controller, config
        if shadow is None and config.shadow_forecaster:
            from testbed import plugins

            shadow = plugins.forecaster(config.shadow_forecaster)
        self.shadow = shadow
        self.world = world if world is not None else make_world(scenario, data, recorder=config.recorder)
        self.schedule = ForecastSchedule(scenario.dt_s, config.latency, config.fixed_latency_s)
        self.context = self.world.scene.context() if forecaster is not None else None
        self._to_score: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._horizon_steps = int(round(HORIZON_STEPS * FORECAST_DT_S / scenario.dt_s))
        self.terminated = self.stopped = False
        self.forecast_seen = Forecast.empty()
        self._prepared_at, self._obs = -1, None
        if controller is not None:
            controller.reset(scenario, self.world.scene)

    @property
    def done(self) -> bool:
        return self.terminated or self.stopped or self.world.done

    def step(self, command: tuple[float, float] | None = None) -> StepResult:
        """Advance one simulation step (the controller's command, or ``command`` when given)."""
        obs = self.prepare()
        if command is None:
            if self.controller is None:
                raise ValueError("Episode.step: no controller, so a command (v, omega) is required")
            t0 = time.perf_counter()
            command = self.controller.act(obs, self.forecast_seen)
            wall_ms = (time.perf_counter() - t0) * 1000.0
            plan = self.controller.planned_states() if isinstance(self.controller, ReportsPlan) else None
            self.world.recorder.record_controller(wall_ms, plan)
        return self.advance(command)

    def prepare(self) -> ControlObservation:
        """The decision point of this step: issue a forecast when one is due, then return the observation;
        ``forecast_seen`` is the forecast a controller may act on now (idempotent until ``advance``)."""
        world, rec = self.world, self.world.recorder
        if self._prepared_at == world.step_index:
            return self._obs
        now = world.time_s
        if self.forecaster is not None and self.schedule.due(world.step_index):
            issued = forecast_agents(world, self.forecaster, self.context, self.config.forecast_radius_m,
                                     self.config.max_forecast_agents, self.shadow)
            ready = self.schedule.submit(now, issued)
            if issued is None:
                rec.forecaster_ms.append(0.0)
            else:
                avail = world.step_index + int(math.ceil((ready - now) / world.dt_s - 1e-9))
                rec.record_forecast(world.step_index, avail, issued.ids, issued.trajectories, issued.probabilities,
                                    issued.wall_ms, issued.dt_s)
                self._to_score.append((world.step_index, issued.ids, at_forecast_steps(issued.trajectories, issued.dt_s),
                                       issued.shadow_trajectories))
        self._obs = world.control_observation()
        self.forecast_seen = self.schedule.seen(now, self._obs.agent_ids)
        self._prepared_at = world.step_index
        return self._obs

    def advance(self, command: tuple[float, float]) -> StepResult:
        """Apply ``command`` for one step (World.step writes the recorder), score due forecasts, check the end."""
        self.prepare()
        world = self.world
        res = world.step(float(command[0]), float(command[1]))
        self._score_due_forecasts()
        if world.reached_goal:
            self.terminated = True
        elif self.scenario.end_on_collision and world.recorder.contacts:
            self.stopped = True
        return res

    def _score_due_forecasts(self) -> None:
        """Score forecasts whose horizon has just been simulated against what the agents actually did
        (in replay that is the log; in reactive mode it includes their reactions to the robot). Agents
        not present over the whole horizon are skipped; forecasts cut off by the episode end are not scored.
        A shadow forecast is scored on exactly the same rows."""
        world = self.world
        while self._to_score and world.step_index - self._to_score[0][0] >= self._horizon_steps:
            _, ids, traj, shadow = self._to_score.pop(0)
            actual = world.histories(ids, steps=HORIZON_STEPS, dt_s=FORECAST_DT_S)
            complete = np.isfinite(actual).all(axis=(1, 2))
            if complete.any():
                e = per_sample_errors(traj[complete], actual[complete])
                es = None if shadow is None else per_sample_errors(shadow[complete], actual[complete])
                world.recorder.record_forecast_errors(e.min_ade, e.min_fde, es)

    def record(self, key: str = "", meta: dict | None = None) -> EpisodeRecord:
        """The finished episode as an EpisodeRecord (status ok)."""
        rec = self.world.recorder
        stats = self.controller.episode_stats() if isinstance(self.controller, ReportsStats) else None
        return EpisodeRecord(
            status="ok", **record_base(self.scenario, key, meta), times_s=rec.times_s, robot=rec.robot,
            commands=rec.commands, requested=rec.requested, clipped=rec.clipped, min_dist_agents_m=rec.min_dist_agents_m,
            min_dist_obstacles_m=rec.min_dist_obstacles_m, contacts=list(rec.contacts), controller_ms=rec.controller_ms,
            fallback_steps=stats.fallback_steps if stats else 0, solver_failures=stats.solver_failures if stats else 0,
            infeasible_steps=stats.infeasible_steps if stats else 0, forecaster_ms=rec.forecaster_ms,
            forecast_min_ade_m=rec.forecast_min_ade_m, forecast_min_fde_m=rec.forecast_min_fde_m,
            shadow_min_ade_m=rec.shadow_min_ade_m, shadow_min_fde_m=rec.shadow_min_fde_m,
            terminated=self.terminated, truncated=not self.terminated, arrays=rec.arrays())


def record_base(scenario: Scenario, key: str, meta: dict | None) -> dict:
    """The fields every EpisodeRecord of this scenario carries, ok or failed."""
    return dict(key=key, meta=meta or {}, dt_s=scenario.dt_s, goal=tuple(map(float, scenario.goal)),
                goal_tolerance_m=scenario.goal_tolerance_m, robot_radius_m=scenario.robot.radius_m,
                duration_s=scenario.duration_s)


def run_episode(scenario: Scenario, forecaster: Forecaster | None, controller: Controller, key: str = "",
                data: str | Path | None = None, config: EpisodeConfig = EpisodeConfig(),
                meta: dict | None = None, world: World | None = None, shadow: Forecaster | None = None) -> EpisodeRecord:
    """Run one episode to its end; any failure (forecaster, controller, world) returns a ``failed`` record with its reason."""
    meta = dict(meta or {})
    meta.setdefault("uses_logged_future", isinstance(forecaster, LoggedFutureForecaster))
    base = record_base(scenario, key, meta)
    try:
        episode = Episode(scenario, forecaster, controller, data, config, world, shadow)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        return EpisodeRecord(status="failed", reason=f"world: {type(exc).__name__}: {exc}", **base)
    try:
        t_start = time.perf_counter()
        while not episode.done:
            if config.timeout_s is not None and time.perf_counter() - t_start > config.timeout_s:
                raise EpisodeTimeout(f"episode exceeded its wall-clock timeout of {config.timeout_s} s at "
                                     f"t={episode.world.time_s:.1f} s")
            episode.step()
    except (ForecasterError, EpisodeTimeout) as exc:
        return EpisodeRecord(status="failed", reason=str(exc), **base)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return EpisodeRecord(status="failed", reason=f"{type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})",
                             **base)
    return episode.record(key, meta)


def episode_key(scenario_file: str, scenario: Scenario, forecaster_name: str, controller_name: str) -> str:
    return f"{Path(scenario_file).stem}/{scenario.name}/{forecaster_name}/{controller_name}/seed{scenario.seed}"


def scenario_meta(scenario: Scenario) -> dict:
    d = asdict(scenario)
    d["controller_options"] = [list(kv) for kv in scenario.controller_options]
    return d


def scenario_digest(scenario: Scenario, config: EpisodeConfig | None = None) -> str:
    """Content hash of a scenario (and the loop settings that change outcomes): a rerun redoes an
    episode whose scenario or settings changed under the same key."""
    import hashlib
    import json

    payload = scenario_meta(scenario)
    if config is not None and config.digest_fields() != EpisodeConfig().digest_fields():
        payload = {**payload, "_loop": config.digest_fields()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()[:16]
