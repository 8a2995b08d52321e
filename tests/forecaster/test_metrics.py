"""Open-loop metrics against hand-computed cases and invariances."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forecaster.metrics import displacement, min_ade, min_fde, offroad_fraction, per_sample_errors, summarize


def test_hand_computed_two_modes():
    truth = np.zeros((1, 2, 2))
    truth[0, 1] = [2.0, 0.0]
    pred = np.zeros((1, 2, 2, 2))
    pred[0, 0] = [[0.0, 1.0], [2.0, 1.0]]  # 1 m off at both steps: ADE 1, FDE 1
    pred[0, 1] = [[0.0, 0.0], [2.0, 3.0]]  # ADE 1.5, FDE 3
    e = per_sample_errors(pred, truth)
    assert e.min_ade[0] == pytest.approx(1.0)
    assert e.min_fde[0] == pytest.approx(1.0)
    assert e.joint_fde[0] == pytest.approx(1.0)


def test_independent_vs_joint_fde_differ():
    truth = np.array([[[0.0, 0.0], [4.0, 0.0]]])
    pred = np.array([[[[0.0, 0.0], [4.0, 3.0]],      # ADE 1.5, FDE 3
                      [[0.0, 2.5], [4.0, 0.0]]]])    # ADE 1.25, FDE 0
    pred[0, 0, 0] = [0.0, 0.0]
    e = per_sample_errors(pred, truth)
    assert e.min_ade[0] == pytest.approx(1.25)
    assert e.min_fde[0] == pytest.approx(0.0)
    assert e.joint_fde[0] == pytest.approx(0.0)
    pred2 = np.array([[[[0.0, 0.0], [4.0, 3.0]], [[0.0, 4.0], [4.0, 0.5]]]])  # ADE 1.5 / 2.25; FDE 3 / 0.5
    e2 = per_sample_errors(pred2, truth)
    assert e2.min_ade[0] == pytest.approx(1.5)
    assert e2.min_fde[0] == pytest.approx(0.5)
    assert e2.joint_fde[0] == pytest.approx(3.0)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="do not match"):
        displacement(np.zeros((2, 1, 12, 2)), np.zeros((3, 12, 2)))


def _arrays(n=3, k=4, t=5):
    return st.integers(0, 2**31 - 1).map(lambda s: np.random.default_rng(s)).map(
        lambda r: (r.normal(size=(n, k, t, 2)) * 5, r.normal(size=(n, t, 2)) * 5, r.uniform(0, 2 * np.pi), r.normal(size=2) * 100))


@settings(max_examples=40, deadline=None)
@given(_arrays())
def test_invariant_to_rigid_motion(case):
    pred, truth, angle, shift = case
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    a, b = summarize(pred, truth), summarize(pred @ rot.T + shift, truth @ rot.T + shift)
    assert a.min_ade == pytest.approx(b.min_ade) and a.min_fde == pytest.approx(b.min_fde)
    assert a.joint_fde == pytest.approx(b.joint_fde)


@settings(max_examples=40, deadline=None)
@given(_arrays(k=1))
def test_k1_min_ade_equals_ade(case):
    pred, truth, _, _ = case
    ade = np.linalg.norm(pred[:, 0] - truth, axis=-1).mean()
    assert min_ade(pred, truth) == pytest.approx(ade)
    assert min_fde(pred, truth) == pytest.approx(np.linalg.norm(pred[:, 0, -1] - truth[:, -1], axis=-1).mean())


@settings(max_examples=40, deadline=None)
@given(_arrays(k=3))
def test_adding_a_mode_never_raises_min_ade(case):
    pred, truth, _, _ = case
    extra = np.concatenate([pred, pred[:, :1] + 3.0], axis=1)
    assert min_ade(extra, truth) <= min_ade(pred, truth) + 1e-12
    assert min_fde(extra, truth) <= min_fde(pred, truth) + 1e-12


def test_offroad_fraction():
    mask = np.zeros((10, 10), bool)
    mask[:, :5] = True  # left half on-road
    pts = np.array([[1.0, 1.0], [7.0, 2.0], [4.9, 9.0], [20.0, 3.0]])  # on, off, on, outside
    assert offroad_fraction(pts, mask) == pytest.approx(0.5)
