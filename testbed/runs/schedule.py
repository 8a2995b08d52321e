"""The forecast schedule of the loop: which agents are forecast, when a forecast is issued, when it
reaches the controller (latency), how old it is, and how its rows map onto observation slots.

Every ``FORECAST_DT_S`` (0.4 s) the agents within ``forecast_radius_m`` of the robot (at most
``max_forecast_agents``, nearest first) are forecast from their last 8 positions. With latency
``none`` the forecast is usable at once; ``measured`` delays it by its compute time, ``fixed`` by
``fixed_latency_s``: slow forecasters then act on older forecasts, as on a robot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from forecaster.api import (Forecaster, LoggedFutureForecaster, SceneContext, at_forecast_steps, declared_horizon_steps,
                            safe_predict)
from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS
from testbed.control.base import Forecast

LATENCY_MODES = ("none", "measured", "fixed")


@dataclass(frozen=True)
class Issued:
    """One forecast as issued. Attributes: ids [N] agent ids of its rows; trajectories [N, K, 12, 2] m
    ([N, K, 4.8 s / dt_s, 2] for an oracle with a finer step); probabilities [N, K]; positions [N, 2] and radii [N]
    of the agents when issued; issued_s; wall_ms; shadow_trajectories [N, K', 12, 2] m (at the 0.4 s forecasting
    steps) and shadow_probabilities [N, K']: the shadow forecaster's prediction of the same rows from the same inputs
    (None without one; scored beside the forecast, never seen by the controller); dt_s: the step of
    ``trajectories``."""

    ids: np.ndarray
    trajectories: np.ndarray
    probabilities: np.ndarray
    positions: np.ndarray
    radii: np.ndarray
    issued_s: float
    wall_ms: float
    shadow_trajectories: np.ndarray | None = None
    shadow_probabilities: np.ndarray | None = None
    dt_s: float = FORECAST_DT_S

    def as_forecast(self) -> Forecast:
        """The controller's view: step 0 is each agent's position when issued, then the predicted steps."""
        traj = np.concatenate([np.repeat(self.positions[:, None, None, :], self.trajectories.shape[1], axis=1),
                               self.trajectories], axis=2)
        return Forecast(traj, self.probabilities, self.radii, np.ones(len(self.ids), bool), 0.0, self.dt_s)


def _logged_future(world, ids: np.ndarray, forecaster: Forecaster | None) -> np.ndarray | None:
    """The log's future of ``ids`` at the step ``forecaster`` asks for, for a declared oracle only (None else)."""
    if not isinstance(forecaster, LoggedFutureForecaster):
        return None
    dt = forecaster.future_dt_s
    return world.logged_future(ids, steps=declared_horizon_steps(forecaster.name, dt), dt_s=dt)


def forecast_agents(world, forecaster: Forecaster, ctx: SceneContext | None, radius_m: float, max_agents: int,
                    shadow: Forecaster | None = None) -> Issued | None:
    """Forecast the agents near the robot now (None when there is none); only a declared
    ``LoggedFutureForecaster`` (the oracle) is handed the log's future. ``shadow``, when given, predicts
    the same agents from the same histories (a paired in-episode comparison; its time is not counted)."""
    snap = world.agents_now()
    if len(snap.ids) == 0:
        return None
    dist = np.linalg.norm(snap.positions - world.robot.position, axis=1)
    order = np.argsort(dist, kind="stable")
    order = order[dist[order] <= radius_m][:max_agents]
    if order.size == 0:
        return None
    ids, classes = snap.ids[order], snap.classes[order]
    hist = world.histories(ids, steps=HISTORY_STEPS, dt_s=FORECAST_DT_S)
    future = _logged_future(world, ids, forecaster)
    t0 = time.perf_counter()
    pred = safe_predict(forecaster, hist, ctx, future=future, classes=classes)
    ms = (time.perf_counter() - t0) * 1000.0
    other = None if shadow is None else safe_predict(shadow, hist, ctx, future=_logged_future(world, ids, shadow),
                                                     classes=classes)
    return Issued(ids, pred.trajectories, pred.probabilities, snap.positions[order], snap.radii[order], world.time_s, ms,
                  None if other is None else at_forecast_steps(other.trajectories, other.dt),
                  None if other is None else other.probabilities, pred.dt)


class ForecastSchedule:
    """Period, latency and age of the forecasts one episode's controller sees."""

    def __init__(self, dt_s: float, latency: str = "none", fixed_latency_s: float = 0.0) -> None:
        if latency not in LATENCY_MODES:
            raise ValueError(f"latency must be one of {LATENCY_MODES}, got {latency!r}")
        self.period_steps = max(1, int(round(FORECAST_DT_S / dt_s)))
        self.latency, self.fixed_latency_s = latency, fixed_latency_s
        self._current: tuple[float, Issued | None] | None = None  # (issued_s, forecast or None: nobody to forecast)
        self._pending: tuple[float, float, Issued | None] | None = None

    def due(self, step: int) -> bool:
        return step % self.period_steps == 0

    def delay_s(self, wall_ms: float) -> float:
        return {"none": 0.0, "measured": wall_ms / 1000.0, "fixed": self.fixed_latency_s}[self.latency]

    def submit(self, now_s: float, issued: Issued | None) -> float:
        """Queue a forecast issued now (None: no agent to forecast); returns when it becomes usable."""
        ready = now_s + self.delay_s(issued.wall_ms if issued else 0.0)
        self._pending = (ready, now_s, issued)
        return ready

    def seen(self, now_s: float, slot_ids: np.ndarray) -> Forecast:
        """The newest usable forecast, aged and re-indexed onto the observation's slots."""
        if self._pending is not None and self._pending[0] <= now_s + 1e-9:
            self._current = self._pending[1:]
            self._pending = None
        issued_s, issued = self._current if self._current is not None else (0.0, None)
        fc, ids = (Forecast.empty(), np.zeros(0, int)) if issued is None else (issued.as_forecast(), issued.ids)
        return replace(fc, age_s=now_s - issued_s).aligned_to(ids, slot_ids)

    @property
    def current(self) -> Issued | None:
        """The forecast the controller acts on now (None before the first, or when nobody was near)."""
        return None if self._current is None else self._current[1]
