"""The forecaster contract: what every forecaster takes and returns (see DESIGN.md).

A forecaster maps the last 8 positions of N agents (metres, 0.4 s apart, oldest first,
NaN where not yet observed) and an optional scene to K future trajectories per agent
with probabilities. Forecasters are looked up by registered name or by import path
``package.module:ClassName`` so a team plugs in its own without editing loopcast.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

HISTORY_STEPS = 8
HORIZON_STEPS = 12
FORECAST_DT_S = 0.4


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
        trajectories: float [N, K, 12, 2], metres, world frame.
        probabilities: float [N, K], non-negative, rows sum to 1.
        dt: seconds between future steps (0.4).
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


class ForecasterError(RuntimeError):
    """A forecaster raised or returned an invalid prediction; the message names it."""


@dataclass(frozen=True)
class RegistryEntry:
    factory: Callable[..., Forecaster]
    description: str
    evaluation_only: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, RegistryEntry] = {}


def register(name: str, description: str, evaluation_only: bool = False):
    """Class decorator adding a forecaster to the name registry."""

    def wrap(cls):
        _REGISTRY[name] = RegistryEntry(cls, description, evaluation_only)
        return cls

    return wrap


def available_forecasters() -> dict[str, str]:
    """Registered names and one-line descriptions."""
    _import_builtin_models()
    return {k: v.description for k, v in sorted(_REGISTRY.items())}


def _import_builtin_models() -> None:
    importlib.import_module("forecaster.models")


def load_forecaster(spec: str, **kwargs: Any) -> Forecaster:
    """Build a forecaster from a registered name or ``package.module:ClassName``."""
    _import_builtin_models()
    if spec in _REGISTRY:
        obj = _REGISTRY[spec].factory(**kwargs)
    elif ":" in spec:
        module_name, _, class_name = spec.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValueError(f"forecaster {spec!r}: cannot import module {module_name!r}: {exc}") from exc
        if not hasattr(module, class_name):
            raise ValueError(f"forecaster {spec!r}: module {module_name!r} has no attribute {class_name!r}")
        obj = getattr(module, class_name)(**kwargs)
    else:
        raise ValueError(
            f"unknown forecaster {spec!r}; registered names: {', '.join(sorted(_REGISTRY))}, "
            "or give an import path 'package.module:ClassName'"
        )
    if not callable(getattr(obj, "predict", None)):
        raise ValueError(f"forecaster {spec!r}: object of type {type(obj).__name__} has no predict() method")
    if not getattr(obj, "name", None):
        try:
            obj.name = spec
        except AttributeError:
            pass
    return obj


def validate_prediction(pred: Any, num_agents: int, name: str, k: int | None = None) -> Prediction:
    """Check a forecaster's output against the contract; raise ForecasterError naming it."""
    if not isinstance(pred, Prediction):
        raise ForecasterError(f"forecaster {name!r} returned {type(pred).__name__}, expected forecaster.api.Prediction")
    traj = np.asarray(pred.trajectories)
    prob = np.asarray(pred.probabilities)
    if traj.ndim != 4 or traj.shape[0] != num_agents or traj.shape[2:] != (HORIZON_STEPS, 2):
        raise ForecasterError(
            f"forecaster {name!r}: trajectories have shape {traj.shape}, expected [{num_agents}, K, {HORIZON_STEPS}, 2]"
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
    if abs(float(pred.dt) - FORECAST_DT_S) > 1e-9:
        raise ForecasterError(f"forecaster {name!r}: dt={pred.dt}, expected {FORECAST_DT_S}")
    return Prediction(traj.astype(np.float64, copy=False), prob.astype(np.float64, copy=False), FORECAST_DT_S)


def safe_predict(forecaster: Forecaster, history: np.ndarray, scene: SceneContext | None, k: int | None = None) -> Prediction:
    """Call ``predict`` and validate; any exception becomes a ForecasterError naming the forecaster."""
    name = getattr(forecaster, "name", type(forecaster).__name__)
    try:
        pred = forecaster.predict(history, scene)
    except ForecasterError:
        raise
    except Exception as exc:  # noqa: BLE001 - re-raised with the forecaster's name
        raise ForecasterError(f"forecaster {name!r} raised {type(exc).__name__}: {exc}") from exc
    return validate_prediction(pred, history.shape[0], name, k)
