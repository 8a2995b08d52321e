"""The forecaster contract: what every forecaster takes and returns (see DESIGN.md).

A forecaster maps the last 8 positions of N agents (metres, 0.4 s apart, oldest first,
NaN where not yet observed) and an optional scene to K future trajectories per agent
with probabilities. Optional behaviour is declared, never guessed from attributes:
``LoggedFutureForecaster`` (an oracle: it is handed the logged future), ``SceneFreeForecaster``
(needs no scene context), ``HasCheckpointId`` (names the weights its output depends on).
The name registry and the loader live in ``forecaster.registry``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS, horizon_steps_at

__all__ = ["FORECAST_DT_S", "HISTORY_STEPS", "HORIZON_STEPS", "Forecaster", "ForecasterError", "LoggedFutureForecaster",
           "Prediction", "SceneContext", "SceneFreeForecaster", "ClassAwareForecaster", "HasCheckpointId", "at_forecast_steps", "safe_predict",
           "declared_horizon_steps", "validate_prediction"]


@dataclass(frozen=True)
class SceneContext:
    """What a forecaster may know about the scene.

    Attributes:
        scene_id: ``<scene>_<video>``, e.g. ``quad_0``, or ``synthetic``.
        image: uint8 [H, W, 3] BGR reference image, or None for scenes without one.
        meters_per_pixel: scale of ``image``; world = pixel * meters_per_pixel.
        walkable: optional bool [H, W] mask, True where agents can walk.
        semantic: optional uint8 [H, W] label map (e.g. Y-Net's mask).
    """

    scene_id: str
    image: np.ndarray | None = None
    meters_per_pixel: float = 1.0
    walkable: np.ndarray | None = None
    semantic: np.ndarray | None = None


@dataclass(frozen=True)
class Prediction:
    """K future trajectories per agent.

    Attributes:
        trajectories: float [N, K, 12, 2], metres, world frame ([N, K, 4.8 s / dt, 2] for an oracle with a finer
            ``future_dt_s``).
        probabilities: float [N, K], non-negative, rows sum to 1.
        dt: seconds between future steps (0.4; an oracle's ``future_dt_s``).
    """

    trajectories: np.ndarray
    probabilities: np.ndarray
    dt: float = FORECAST_DT_S

    @property
    def num_agents(self) -> int:
        return int(self.trajectories.shape[0])

    @property
    def num_modes(self) -> int:
        return int(self.trajectories.shape[1])


@runtime_checkable
class Forecaster(Protocol):
    """One method: ``predict(history [N,8,2] m, scene) -> Prediction``."""

    name: str

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction: ...


class LoggedFutureForecaster(ABC):
    """Declares an oracle: the caller hands it the agents' logged future (ground truth).

    Only forecasters that subclass this ever see the future; the episode record says so
    (``meta['uses_logged_future']``). ``future_dt_s`` is the step of the future it is handed and returns: the
    forecasting step, or a divisor of it (an oracle that also knows what happens between two 0.4 s samples)."""

    name: str
    future_dt_s: float = FORECAST_DT_S

    @abstractmethod
    def predict_with_future(self, history: np.ndarray, scene: "SceneContext | None", future: np.ndarray) -> "Prediction":
        """``future``: float [N, 4.8 s / future_dt_s, 2] metres, the logged positions (NaN where the log ends)."""

    def predict(self, history: np.ndarray, scene: "SceneContext | None") -> "Prediction":
        raise ForecasterError(f"forecaster {self.name!r} is an oracle: call predict_with_future(history, scene, future)")


class SceneFreeForecaster:
    """Declares that ``predict`` ignores the scene: callers may pass ``scene=None`` and skip loading it."""


class ClassAwareForecaster:
    """Declares that ``predict`` also takes the agents' classes, ``predict(history, scene, classes=...)``
    with ``classes`` str [N] SDD labels (``Pedestrian``, ``Biker``, ``Skater``, ``Cart``, ``Car``,
    ``Bus``). Callers that know the classes (the testbed loop; ``forecaster eval`` for a CSV with a
    ``label`` column) pass them through :func:`safe_predict`; without them the forecaster must assume
    pedestrians."""


@runtime_checkable
class HasCheckpointId(Protocol):
    """A forecaster that names what its output depends on (weights, fitted parameters) as a short digest."""

    def checkpoint_id(self) -> str: ...


class ForecasterError(RuntimeError):
    """A forecaster raised or returned an invalid prediction; the message names it."""


def declared_horizon_steps(name: str, dt_s: float) -> int:
    """Steps over the 4.8 s horizon at a forecaster's declared step ``dt_s``; ForecasterError naming it and the
    value when ``dt_s`` does not divide the 0.4 s forecasting step."""
    try:
        return horizon_steps_at(dt_s)
    except ValueError as exc:
        raise ForecasterError(f"forecaster {name!r}: future_dt_s = {dt_s}: {exc}") from exc


def validate_prediction(pred: Any, num_agents: int, name: str, k: int | None = None,
                        dt_s: float = FORECAST_DT_S) -> Prediction:
    """Check a forecaster's output against the contract (steps of ``dt_s``, 0.4 s unless an oracle declares a
    finer ``future_dt_s``); raise ForecasterError naming it."""
    if not isinstance(pred, Prediction):
        raise ForecasterError(f"forecaster {name!r} returned {type(pred).__name__}, expected forecaster.api.Prediction")
    traj = np.asarray(pred.trajectories)
    prob = np.asarray(pred.probabilities)
    steps = declared_horizon_steps(name, dt_s)
    if traj.ndim != 4 or traj.shape[0] != num_agents or traj.shape[2:] != (steps, 2):
        raise ForecasterError(
            f"forecaster {name!r}: trajectories have shape {traj.shape}, expected [{num_agents}, K, {steps}, 2]"
        )
    if k is not None and traj.shape[1] != k:
        raise ForecasterError(f"forecaster {name!r}: returned K={traj.shape[1]} modes, expected K={k}")
    if prob.shape != traj.shape[:2]:
        raise ForecasterError(f"forecaster {name!r}: probabilities have shape {prob.shape}, expected {traj.shape[:2]}")
    if not np.all(np.isfinite(traj)):
        raise ForecasterError(f"forecaster {name!r}: trajectories contain NaN or inf ({int((~np.isfinite(traj)).sum())} values)")
    if not np.all(np.isfinite(prob)) or np.any(prob < 0):
        raise ForecasterError(f"forecaster {name!r}: probabilities must be finite and non-negative")
    if num_agents and not np.allclose(prob.sum(axis=1), 1.0, atol=1e-4):
        raise ForecasterError(
            f"forecaster {name!r}: probabilities must sum to 1 per agent (got sums {prob.sum(axis=1)[:5]}...)"
        )
    if abs(float(pred.dt) - dt_s) > 1e-9:
        raise ForecasterError(f"forecaster {name!r}: dt={pred.dt}, expected {dt_s}")
    return Prediction(traj.astype(np.float64, copy=False), prob.astype(np.float64, copy=False), dt_s)


def at_forecast_steps(trajectories: np.ndarray, dt_s: float) -> np.ndarray:
    """[..., 12, 2]: the forecasting steps (0.4 s, 0.8 s, ...) of trajectories [..., 4.8 s / dt_s, 2], so a finer
    oracle is scored by the same metric functions as every other forecaster."""
    stride = horizon_steps_at(dt_s) // HORIZON_STEPS
    return np.asarray(trajectories)[..., stride - 1::stride, :]


def safe_predict(forecaster: Forecaster, history: np.ndarray, scene: SceneContext | None, k: int | None = None,
                 future: np.ndarray | None = None, classes: np.ndarray | None = None) -> Prediction:
    """Call ``predict`` (or, for a declared oracle, ``predict_with_future``) and validate; any exception
    becomes a ForecasterError naming the forecaster. ``future`` is used only by ``LoggedFutureForecaster``s,
    ``classes`` (str [N]) only by ``ClassAwareForecaster``s."""
    name = getattr(forecaster, "name", type(forecaster).__name__)
    try:
        if isinstance(forecaster, LoggedFutureForecaster):
            if future is None:
                raise ForecasterError(f"forecaster {name!r} is an oracle and needs the logged future, which this caller "
                                      f"does not have (synthetic crowds have none)")
            pred = forecaster.predict_with_future(history, scene, future)
        elif isinstance(forecaster, ClassAwareForecaster) and classes is not None:
            pred = forecaster.predict(history, scene, classes=classes)  # type: ignore[call-arg]
        else:
            pred = forecaster.predict(history, scene)
    except ForecasterError:
        raise
    except Exception as exc:  # noqa: BLE001 - re-raised with the forecaster's name
        raise ForecasterError(f"forecaster {name!r} raised {type(exc).__name__}: {exc}") from exc
    dt_s = forecaster.future_dt_s if isinstance(forecaster, LoggedFutureForecaster) else FORECAST_DT_S
    return validate_prediction(pred, history.shape[0], name, k, dt_s)
