"""Deliberately broken forecasters, importable by path, for failure-handling tests and demos."""

from __future__ import annotations

import numpy as np

from forecaster.api import Prediction, SceneContext


class CrashingForecaster:
    """Raises on every call: its episodes must be recorded as failed, the sweep must go on."""

    name = "crashing"
    needs_scene = False

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        raise RuntimeError("deliberate crash")


class NaNForecaster:
    """Returns NaN trajectories: must be rejected with the forecaster's name."""

    name = "nan"
    needs_scene = False

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        n = len(history)
        return Prediction(np.full((n, 1, 12, 2), np.nan), np.ones((n, 1)))
