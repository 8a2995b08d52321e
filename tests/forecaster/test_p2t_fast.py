"""The ``p2t`` fast path (issue 15) against the frozen legacy path; VI early stop; num_threads."""

import numpy as np
import pytest
import torch

from forecaster.api import SceneContext
from forecaster.models.p2t.forecaster import DEFAULT_WEIGHTS, P2TForecaster, torch_threads
from forecaster.models.p2t.legacy import legacy_predict
from forecaster.models.p2t.legacy import soft_value_iteration as legacy_vi
from forecaster.models.p2t.mdp import soft_value_iteration

torch.set_num_threads(1)
needs_weights = pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="no trained p2t generator weights")


def histories(n=6, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(8) * 0.4
    v = rng.normal(0, 1.0, (n, 2))
    v[0] = 0.0  # one standing agent
    h = rng.uniform(5, 15, (n, 1, 2)) + t[None, :, None] * v[:, None]
    h[1, :5] = np.nan  # short history
    return h


def scene():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (500, 500, 3), dtype=np.uint8)
    walk = np.ones((500, 500), bool)
    walk[:, 350:] = False
    sem = rng.integers(0, 6, (500, 500), dtype=np.uint8)
    return SceneContext("tiny", img, 0.04, walk, sem)


@needs_weights
@pytest.mark.parametrize("with_scene", [False, True])
def test_fast_path_equals_legacy(with_scene):
    f = P2TForecaster(rollouts=60, goals=10, cv_mode=False)  # the legacy path predates the CV mode
    ctx = scene() if with_scene else None
    h = histories()
    new, old = f.predict(h, ctx), legacy_predict(f, h, ctx)
    # same seed, same random draws: only floating-point association differs
    np.testing.assert_allclose(new.trajectories, old.trajectories, atol=1e-4)
    np.testing.assert_allclose(new.probabilities, old.probabilities, atol=1e-9)
    legacy = P2TForecaster(rollouts=60, goals=10, legacy=True).predict(h, ctx)
    np.testing.assert_array_equal(legacy.trajectories, old.trajectories)


@needs_weights
def test_fast_path_chunks_like_legacy():
    # more agents than one chunk: the random stream is consumed chunk by chunk in the same order
    f = P2TForecaster(rollouts=40, goals=8, chunk=4, cv_mode=False)
    h = histories(9, seed=3)
    np.testing.assert_allclose(f.predict(h, scene()).trajectories, legacy_predict(f, h, scene()).trajectories, atol=1e-4)


def test_vi_early_stop_matches_full_vi_within_tolerance():
    g = torch.Generator().manual_seed(0)
    r = -4.0 - 2.0 * torch.rand((64, 25, 25), generator=g)  # rewards below -log 4: values converge
    goal = torch.randint(0, 625, (64,), generator=g)
    full = soft_value_iteration(r, goal)
    np.testing.assert_array_equal(full.log_pi.numpy(), legacy_vi(r, goal).log_pi.numpy())
    for tol in (1e-3, 1e-5):
        early = soft_value_iteration(r, goal, tol=tol)
        assert (early.value != full.value).flatten(1).any(1).any()  # some rows did stop early
        reach = full.value > -1e5
        dv = (early.value - full.value)[reach].abs().max().item()
        assert dv <= 40 * tol
        assert (early.log_pi.exp() - full.log_pi.exp()).abs().max().item() < 10 * tol
    # rewards near 0 never converge within 40 steps: the early stop changes nothing
    r2 = -1.0 - torch.rand((8, 25, 25), generator=g)
    goal2 = torch.randint(0, 625, (8,), generator=g)
    np.testing.assert_array_equal(soft_value_iteration(r2, goal2, tol=1e-3).value.numpy(),
                                  soft_value_iteration(r2, goal2).value.numpy())


def test_torch_threads_context_restores():
    prev = torch.get_num_threads()
    with torch_threads(2):
        assert torch.get_num_threads() == 2
    assert torch.get_num_threads() == prev
    with torch_threads(None):
        assert torch.get_num_threads() == prev


@needs_weights
def test_num_threads_is_honoured(monkeypatch):
    seen = []
    f = P2TForecaster(rollouts=20, goals=5, num_threads=2)
    orig = f._predict
    monkeypatch.setattr(f, "_predict", lambda h, s, c=None: (seen.append(torch.get_num_threads()), orig(h, s, c))[1])
    prev = torch.get_num_threads()
    f.predict(histories(2), None)
    assert seen == [2] and torch.get_num_threads() == prev
    with pytest.raises(ValueError, match="num_threads"):
        P2TForecaster(num_threads=0)


@needs_weights
def test_raster_cache_follows_the_scene_arrays():
    f = P2TForecaster(rollouts=20, goals=5, cv_mode=False)  # compared with the legacy path
    h = histories(3)
    a = scene()
    f.predict(h, a)
    img2 = a.image.copy()
    img2[:] = 255 - img2  # a different scene under the same id: must not reuse the cached rasters
    b = SceneContext(a.scene_id, img2, a.meters_per_pixel, a.walkable, a.semantic)
    np.testing.assert_allclose(f.predict(h, b).trajectories, legacy_predict(f, h, b).trajectories, atol=1e-4)
    c = SceneContext("bare", a.image, a.meters_per_pixel, None, None)  # image without masks
    np.testing.assert_allclose(f.predict(h, c).trajectories, legacy_predict(f, h, c).trajectories, atol=1e-4)
