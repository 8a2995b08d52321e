"""Simple forecasters that bracket every comparison: static, constant velocity, CV-noise, oracle.

``cv-noise`` is the strongest simple multimodal baseline: K samples of the CV extrapolation
with heading, speed and additive velocity perturbations. Its noise parameters are fitted on
the validation split (``forecaster fit cv-noise``), stored in ``forecaster/weights/cv_noise.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from forecaster.api import LoggedFutureForecaster, Prediction, SceneContext, SceneFreeForecaster
from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS, horizon_steps_at
from forecaster.digest import source_digest

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
CV_NOISE_PARAMS = WEIGHTS_DIR / "cv_noise.json"


def _check_history(history: np.ndarray) -> np.ndarray:
    h = np.asarray(history, dtype=float)
    if h.ndim != 3 or h.shape[1:] != (HISTORY_STEPS, 2):
        raise ValueError(f"history must be [N, {HISTORY_STEPS}, 2] metres, got shape {h.shape}")
    return h


def last_observed(history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position [N,2], step index [N]) of each agent's newest finite point (zeros/-1 when none)."""
    valid = np.isfinite(history).all(axis=-1)
    idx = HISTORY_STEPS - 1 - np.argmax(valid[:, ::-1], axis=1)
    idx = np.where(valid.any(axis=1), idx, -1)
    pos = history[np.arange(len(history)), np.maximum(idx, 0)]
    return np.where((idx >= 0)[:, None], pos, 0.0), idx


def fit_velocity(history: np.ndarray, fit_steps: int = 4) -> np.ndarray:
    """Least-squares velocity [N,2] (m/s) over the newest ``fit_steps`` finite points; 0 with fewer than 2."""
    h = _check_history(history)
    valid = np.isfinite(h).all(axis=-1)
    recent = valid & (np.arange(HISTORY_STEPS) >= HISTORY_STEPS - fit_steps)[None]
    w = np.where((recent.sum(axis=1) >= 2)[:, None], recent, valid).astype(float)
    t = np.arange(HISTORY_STEPS, dtype=float) * FORECAST_DT_S
    sw = np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    t_mean = (w * t).sum(axis=1, keepdims=True) / sw
    x = np.nan_to_num(h)
    x_mean = (w[..., None] * x).sum(axis=1) / sw
    dt = (t[None] - t_mean) * w
    denom = (dt * (t[None] - t_mean)).sum(axis=1)
    num = (dt[..., None] * (x - x_mean[:, None])).sum(axis=1)
    vel = num / np.maximum(denom, 1e-12)[:, None]
    return np.where((w.sum(axis=1) >= 2)[:, None], vel, 0.0)


def extrapolate(history: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """CV futures [N, ..., 12, 2] from the newest observed point for velocities [N, ..., 2]."""
    pos, idx = last_observed(history)
    steps = (HISTORY_STEPS - 1 - np.maximum(idx, 0))[:, None] + np.arange(1, HORIZON_STEPS + 1)[None]
    t = steps * FORECAST_DT_S
    extra = velocity.ndim - 2
    pos = pos.reshape(pos.shape[0], *([1] * extra), 1, 2)
    t = t.reshape(t.shape[0], *([1] * extra), HORIZON_STEPS, 1)
    return pos + t * velocity[..., None, :]


class Static(SceneFreeForecaster):
    name = "static"

    def checkpoint_id(self) -> str:
        return source_digest(type(self))

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        h = _check_history(history)
        pos, _ = last_observed(h)
        traj = np.repeat(pos[:, None, None, :], HORIZON_STEPS, axis=2)
        return Prediction(traj, np.ones((len(h), 1)))


class ConstantVelocity(SceneFreeForecaster):
    name = "cv"

    def __init__(self, fit_steps: int = 4):
        if not 2 <= fit_steps <= HISTORY_STEPS:
            raise ValueError(f"cv: fit_steps must be in [2, {HISTORY_STEPS}], got {fit_steps}")
        self.fit_steps = fit_steps

    def checkpoint_id(self) -> str:
        return source_digest(type(self), extra=f"fit_steps={self.fit_steps}")

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        h = _check_history(history)
        traj = extrapolate(h, fit_velocity(h, self.fit_steps))[:, None]
        return Prediction(traj, np.ones((len(h), 1)))


@dataclass(frozen=True)
class CVNoiseParams:
    """Noise of ``cv-noise``, fitted on the validation split.

    Attributes:
        heading_std_rad: std of the heading perturbation.
        speed_log_std: std of log speed factor.
        velocity_std_mps: std of an additive isotropic velocity (lets stationary agents start moving).
        fit_steps: points used to fit the velocity.
    """

    heading_std_rad: float = 0.25
    speed_log_std: float = 0.3
    velocity_std_mps: float = 0.1
    fit_steps: int = 4

    @staticmethod
    def load(path: Path = CV_NOISE_PARAMS) -> "CVNoiseParams":
        if not path.is_file():
            return CVNoiseParams()
        raw = json.loads(path.read_text())
        return CVNoiseParams(**raw["params"])

    def as_dict(self) -> dict:
        return asdict(self)


class ConstantVelocityNoise(SceneFreeForecaster):
    """Mode 0 is the plain CV extrapolation; modes 1..K-1 are perturbed. Equal probabilities.

    The K perturbations are drawn once from ``seed`` and shared by all agents, so a prediction
    does not depend on which other agents are in the batch (deterministic for a seed).
    """

    name = "cv-noise"

    def __init__(self, k: int = 20, seed: int = 0, params: CVNoiseParams | None = None):
        if k < 1:
            raise ValueError(f"cv-noise: k must be >= 1, got {k}")
        self.k = k
        self.seed = seed
        self.params = params or CVNoiseParams.load()
        rng = np.random.default_rng(seed)
        z = rng.standard_normal((k, 4))
        z[0] = 0.0
        self._heading = z[:, 0] * self.params.heading_std_rad
        self._speed = np.exp(z[:, 1] * self.params.speed_log_std)
        self._additive = z[:, 2:] * self.params.velocity_std_mps

    def checkpoint_id(self) -> str:
        return source_digest(type(self), CV_NOISE_PARAMS, extra=f"k={self.k} seed={self.seed} {self.params!r}")

    def perturbed_velocities(self, velocity: np.ndarray) -> np.ndarray:
        """[N, K, 2] velocities from [N, 2]."""
        c, s = np.cos(self._heading), np.sin(self._heading)
        vx, vy = velocity[:, None, 0], velocity[:, None, 1]
        rot = np.stack([c * vx - s * vy, s * vx + c * vy], axis=-1)
        return rot * self._speed[None, :, None] + self._additive[None]

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        h = _check_history(history)
        vel = self.perturbed_velocities(fit_velocity(h, self.params.fit_steps))
        return Prediction(extrapolate(h, vel), np.full((len(h), self.k), 1.0 / self.k))


class Oracle(LoggedFutureForecaster, SceneFreeForecaster):
    """Returns the logged future it is handed (metres); missing steps held at the last known point."""

    name = "oracle"

    def checkpoint_id(self) -> str:
        return source_digest(type(self))

    def predict_with_future(self, history: np.ndarray, scene: SceneContext | None, future: np.ndarray) -> Prediction:
        h = _check_history(history)
        fut = np.array(future, dtype=float)
        steps = horizon_steps_at(self.future_dt_s)
        if fut.shape != (len(h), steps, 2):
            hint = "" if steps == HORIZON_STEPS else " (closed loop only: TrajNet's files hold 0.4 s samples)"
            raise ValueError(f"{self.name}: future must be [N={len(h)}, {steps}, 2] metres at {self.future_dt_s} s, "
                             f"got shape {fut.shape}{hint}")
        pos, _ = last_observed(h)
        prev = pos
        for t in range(steps):
            bad = ~np.isfinite(fut[:, t]).all(axis=1)
            fut[bad, t] = prev[bad]
            prev = fut[:, t]
        return Prediction(fut[:, None], np.ones((len(h), 1)), self.future_dt_s)


class DenseOracle(Oracle):
    """The logged future at 0.1 s (the world's default step), not only at the 0.4 s forecasting steps: what a
    box does between two samples (SDD's car boxes jump by up to 1.4 m and back, README "The MPC") is shown too.
    Closed loop only (TrajNet's files hold 0.4 s samples); the bound on what any forecast could tell the robot."""

    name = "oracle-dense"
    future_dt_s = 0.1
