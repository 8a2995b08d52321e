"""Deliberately broken forecasters and a controller that never moves, importable by path, for failure-handling
tests, the timeout forensics' tests and demos (``--controller testbed.models_for_tests:StandStill``)."""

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


class StandStill:
    """A controller that never moves: any contact is the agent walking into the robot, and every episode it
    drives times out (what the timeout forensics are tested on)."""

    name = "stand"

    def reset(self, scenario, scene) -> None:
        pass

    def act(self, observation, forecast) -> tuple[float, float]:
        return 0.0, 0.0
