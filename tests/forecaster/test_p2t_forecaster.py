"""``p2t`` passes the forecaster contract (shapes, NaN-padded histories, determinism, no scene) and runs on SDD."""

import numpy as np
import pytest
import torch

from forecaster.api import SceneContext, safe_predict
from forecaster.registry import load_forecaster
from forecaster.models.p2t.forecaster import DEFAULT_WEIGHTS

torch.set_num_threads(1)
pytestmark = pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="no trained p2t generator weights")
FAST = {"rollouts": 40, "goals": 10}


def straight_history(n=3, v=(1.0, 0.5)):
    t = np.arange(8) * 0.4
    return np.stack([np.stack([t * v[0] + 5 + i, t * v[1] + 5], axis=1) for i in range(n)])


def small_scene():
    img = np.full((400, 400, 3), 90, np.uint8)
    walk = np.ones((400, 400), bool)
    walk[:, 300:] = False
    return SceneContext("tiny", img, 0.05, walk, None)


@pytest.fixture(scope="module")
def p2t():
    return load_forecaster("p2t", **FAST)


@pytest.mark.parametrize("scene", [None, "tiny"])
def test_contract_shapes_and_nan_padding(p2t, scene):
    ctx = small_scene() if scene else None
    h = straight_history(4)
    h[1, :6] = np.nan  # short history
    h[2, :7] = np.nan  # a single observation: falls back to cv-noise
    h[3] = h[3, -1]    # standing still
    pred = safe_predict(p2t, h, ctx, k=20)
    assert pred.trajectories.shape == (4, 20, 12, 2)
    np.testing.assert_allclose(pred.probabilities.sum(axis=1), 1.0)
    # every agent's modes start near its last observed position (metres)
    first = pred.trajectories[:, :, 0]
    assert np.all(np.linalg.norm(first - h[:, -1][:, None], axis=-1) < 2.0)


def test_contract_empty_batch_determinism_and_seed(p2t):
    assert safe_predict(p2t, np.zeros((0, 8, 2)), None).trajectories.shape == (0, 20, 12, 2)
    h = straight_history(2)
    a = p2t.predict(h, small_scene())
    b = load_forecaster("p2t", **FAST).predict(h, small_scene())
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    c = load_forecaster("p2t", seed=1, **FAST).predict(h, small_scene())
    assert not np.allclose(a.trajectories, c.trajectories)


def test_k_and_checkpoint_path():
    f = load_forecaster("p2t", k=5, rollouts=20, goals=5)
    assert f.checkpoint_path == str(DEFAULT_WEIGHTS)
    assert f.predict(straight_history(1), None).trajectories.shape == (1, 5, 12, 2)
    with pytest.raises(ValueError, match="rollouts"):
        load_forecaster("p2t", k=20, rollouts=10)


def test_real_scene_beats_constant_velocity(sdd_root):
    from forecaster.data import load_split
    from forecaster.evaluate import evaluate

    s = load_split("test", sdd_root)
    s = s.select(np.nonzero(s.scene_id == "coupa_0")[0][:24])
    res, traj, prob = evaluate(load_forecaster("p2t", **FAST), s, sdd_root)
    cv, _, _ = evaluate(load_forecaster("cv"), s, sdd_root)
    assert traj.shape == (24, 20, 12, 2) and np.isfinite(traj).all()
    assert res.min_ade_px < cv.min_ade_px and res.min_fde_px < cv.min_fde_px


def test_cv_mode_replaces_the_least_likely_mode_only():
    # a runner at 4.5 m/s: one mode is exactly its constant-velocity extrapolation, in the slot of the
    # least likely generator mode, with that mode's probability; every other mode is the generator's
    h = straight_history(2, v=(4.5, 0.0))
    with_cv = load_forecaster("p2t", **FAST).predict(h, small_scene())
    without = load_forecaster("p2t", cv_mode=False, **FAST).predict(h, small_scene())
    t = 0.4 * np.arange(1, 13)
    cv = h[:, -1][:, None] + np.array([4.5, 0.0]) * t[:, None]
    np.testing.assert_array_equal(with_cv.probabilities, without.probabilities)
    for i in range(2):
        j = int(np.argmin(without.probabilities[i]))
        np.testing.assert_allclose(with_cv.trajectories[i, j], cv[i], atol=1e-9)
        others = np.arange(20) != j
        np.testing.assert_array_equal(with_cv.trajectories[i, others], without.trajectories[i, others])
        # the generator's own modes fall short of the runner's pace: the CV mode adds what they miss
        assert np.linalg.norm(without.trajectories[i, :, -1] - cv[i, -1], axis=-1).min() > 0.5


def test_a_still_agent_gets_cv_noise_modes_and_a_walker_does_not():
    # a standing agent: the 2nd..7th least likely modes become cv-noise's first 6 samples (its box wobble);
    # a 1.2 m/s walker keeps every generator mode but the CV one
    from forecaster.models.p2t.forecaster import STILL_JITTER_MODES

    h = np.concatenate([straight_history(1, v=(0.0, 0.0)), straight_history(1, v=(1.2, 0.0))])
    plain = load_forecaster("p2t", still_jitter=0, **FAST).predict(h, small_scene())
    jitter = load_forecaster("p2t", **FAST).predict(h, small_scene())
    noise = load_forecaster("cv-noise").predict(h[:1], None).trajectories[0]
    np.testing.assert_array_equal(jitter.probabilities, plain.probabilities)
    order = np.argsort(plain.probabilities[0], kind="stable")
    replaced = order[1:1 + STILL_JITTER_MODES]
    np.testing.assert_allclose(jitter.trajectories[0, replaced], noise[:STILL_JITTER_MODES], atol=1e-9)
    kept = np.setdiff1d(np.arange(20), replaced)
    np.testing.assert_array_equal(jitter.trajectories[0, kept], plain.trajectories[0, kept])
    np.testing.assert_array_equal(jitter.trajectories[1], plain.trajectories[1])
    # the jitter modes stay near the standing point, the generator's modes they replace wander farther
    start = h[0, -1]
    assert np.abs(jitter.trajectories[0, replaced] - start).max() < np.abs(plain.trajectories[0, replaced] - start).max()
    with pytest.raises(ValueError, match="still_jitter"):
        load_forecaster("p2t", still_jitter=-1, **FAST)
