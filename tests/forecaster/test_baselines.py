"""Baselines and the forecaster contract (shapes, NaN-padded histories, determinism)."""

import numpy as np
import pytest

from forecaster.api import ForecasterError, Prediction, at_forecast_steps, safe_predict, validate_prediction
from forecaster.constants import horizon_steps_at
from forecaster.registry import load_forecaster
from forecaster.models.baselines import ConstantVelocity, ConstantVelocityNoise, DenseOracle, Oracle, fit_velocity

CONTRACT_MODELS = ["static", "cv", "cv-noise"]


def straight_history(n=3, v=(1.0, 0.5)):
    t = np.arange(8) * 0.4
    return np.stack([np.stack([t * v[0] + i, t * v[1]], axis=1) for i in range(n)])


@pytest.mark.parametrize("name", CONTRACT_MODELS)
def test_contract_shapes_and_nan_padding(name):
    f = load_forecaster(name)
    h = straight_history(4)
    h[1, :6] = np.nan  # short history
    h[2, :7] = np.nan  # a single observation
    pred = safe_predict(f, h, None)
    assert pred.trajectories.shape[0] == 4 and pred.trajectories.shape[2:] == (12, 2)
    np.testing.assert_allclose(pred.probabilities.sum(axis=1), 1.0)


@pytest.mark.parametrize("name", CONTRACT_MODELS)
def test_contract_empty_batch_and_determinism(name):
    f = load_forecaster(name)
    assert safe_predict(f, np.zeros((0, 8, 2)), None).trajectories.shape[0] == 0
    h = straight_history(2)
    a, b = load_forecaster(name).predict(h, None), load_forecaster(name).predict(h, None)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)


def test_cv_extrapolates_straight_line_exactly():
    h = straight_history(1, v=(1.0, 0.5))
    pred = ConstantVelocity().predict(h, None)
    t = 2.8 + np.arange(1, 13) * 0.4
    np.testing.assert_allclose(pred.trajectories[0, 0], np.stack([t, 0.5 * t], axis=1), atol=1e-9)


def test_cv_short_history_uses_what_is_there():
    h = straight_history(1, v=(2.0, 0.0))
    h[0, :6] = np.nan
    np.testing.assert_allclose(fit_velocity(h), [[2.0, 0.0]], atol=1e-9)
    h[0, 6] = np.nan
    np.testing.assert_allclose(fit_velocity(h), [[0.0, 0.0]])


def test_cv_noise_contains_cv_and_is_seeded():
    h = straight_history(2)
    cv = ConstantVelocity().predict(h, None).trajectories[:, 0]
    noisy = ConstantVelocityNoise(k=20, seed=3).predict(h, None)
    np.testing.assert_allclose(noisy.trajectories[:, 0], cv, atol=1e-9)
    other = ConstantVelocityNoise(k=20, seed=4).predict(h, None)
    assert not np.allclose(noisy.trajectories, other.trajectories)
    # batch independence: an agent's modes do not depend on the rest of the batch
    np.testing.assert_allclose(ConstantVelocityNoise(k=20, seed=3).predict(h[1:], None).trajectories[0], noisy.trajectories[1])


def test_oracle_returns_future_and_requires_it():
    o = Oracle()
    with pytest.raises(ForecasterError, match="predict_with_future"):
        o.predict(straight_history(1), None)
    with pytest.raises(ForecasterError, match="needs the logged future"):
        safe_predict(o, straight_history(1), None)
    fut = np.arange(24, dtype=float).reshape(1, 12, 2)
    fut[0, 5:] = np.nan
    out = safe_predict(o, straight_history(1), None, future=fut).trajectories[0, 0]
    np.testing.assert_allclose(out[:5], fut[0, :5])
    np.testing.assert_allclose(out[5:], np.repeat(fut[0, 4:5], 7, axis=0))


def test_dense_oracle_returns_its_finer_future_whose_every_4th_step_is_the_forecast_step():
    o = DenseOracle()
    fut = np.arange(96, dtype=float).reshape(1, 48, 2)
    pred = safe_predict(o, straight_history(1), None, future=fut)
    assert pred.dt == pytest.approx(0.1) and pred.trajectories.shape == (1, 1, 48, 2)
    # the 0.4 s, 0.8 s, ... samples: what Oracle would return from the 12-step future
    np.testing.assert_allclose(at_forecast_steps(pred.trajectories, pred.dt)[0, 0], fut[0, 3::4])
    with pytest.raises(ForecasterError, match=r"oracle-dense.*\[N=1, 48, 2\]"):
        safe_predict(o, straight_history(1), None, future=fut[:, :12])
    with pytest.raises(ValueError, match="does not divide"):
        horizon_steps_at(0.3)

    class Odd(DenseOracle):
        name, future_dt_s = "odd", 0.3

    with pytest.raises(ForecasterError, match=r"'odd'.*0.3 s does not divide the forecasting step 0.4"):
        safe_predict(Odd(), straight_history(1), None, future=np.zeros((1, 16, 2)))


def test_a_forecaster_that_is_not_an_oracle_must_keep_the_0_4_s_step():
    class Fine:
        name = "fine"

        def predict(self, history, scene):
            return Prediction(np.zeros((len(history), 1, 48, 2)), np.ones((len(history), 1)), 0.1)

    with pytest.raises(ForecasterError, match=r"'fine'.*expected \[1, K, 12, 2\]"):
        safe_predict(Fine(), straight_history(1), None)


def test_only_declared_oracles_get_the_future():
    """A forecaster that merely has a set_future/predict_with_future method is not handed the log."""

    class Sneaky:
        name = "sneaky"
        seen = None

        def predict_with_future(self, history, scene, future):
            Sneaky.seen = future
            raise AssertionError("must not be called")

        def predict(self, history, scene):
            return Prediction(np.zeros((len(history), 1, 12, 2)), np.ones((len(history), 1)))

    safe_predict(Sneaky(), straight_history(1), None, future=np.zeros((1, 12, 2)))
    assert Sneaky.seen is None


class _Broken:
    name = "broken"

    def __init__(self, kind):
        self.kind = kind

    def predict(self, history, scene):
        n = len(history)
        if self.kind == "raise":
            raise RuntimeError("boom")
        if self.kind == "nan":
            return Prediction(np.full((n, 2, 12, 2), np.nan), np.full((n, 2), 0.5))
        if self.kind == "shape":
            return Prediction(np.zeros((n, 2, 10, 2)), np.full((n, 2), 0.5))
        return Prediction(np.zeros((n, 2, 12, 2)), np.full((n, 2), 0.7))


@pytest.mark.parametrize("kind,match", [("raise", "raised RuntimeError: boom"), ("nan", "NaN"), ("shape", r"shape \(2, 2, 10, 2\)"), ("prob", "sum to 1")])
def test_invalid_outputs_name_the_forecaster(kind, match):
    with pytest.raises(ForecasterError, match=match) as info:
        safe_predict(_Broken(kind), straight_history(2), None)
    assert "'broken'" in str(info.value)


def test_lookup_by_import_path_and_unknown_name():
    f = load_forecaster("forecaster.models.baselines:ConstantVelocity")
    assert isinstance(f, ConstantVelocity)
    with pytest.raises(ValueError, match="registered names: .*cv-noise"):
        load_forecaster("nope")
    with pytest.raises(ValueError, match="has no attribute"):
        load_forecaster("forecaster.models.baselines:Nope")


def test_validate_prediction_rejects_wrong_type():
    with pytest.raises(ForecasterError, match="expected forecaster.api.Prediction"):
        validate_prediction(np.zeros(3), 1, "x")
