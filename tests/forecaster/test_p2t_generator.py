"""Trajectory generator and k-means (tiny synthetic inputs, no data needed)."""

import numpy as np
import pytest
import torch

from forecaster.models.p2t.generator import (CELL_FEATURES, GeneratorConfig, TrajectoryGenerator, cell_feature_maps,
                                             cv_velocity_cells, waypoints_from_paths)
from forecaster.models.p2t.kmeans import kmeans

torch.set_num_threads(1)
SIZE = 25


def straight_inputs(n=3, speed=0.5, length=8):
    """Agents walking along +x at ``speed`` cells per step, and a straight plan of ``length`` cells ahead."""
    t = np.arange(-7, 1, dtype=float)
    hist = np.zeros((n, 8, 2))
    hist[:, :, 0] = t * speed
    centre = SIZE // 2
    paths = torch.full((n, 30), -1, dtype=torch.long)
    paths[:, :length] = centre * SIZE + centre + torch.arange(length)
    return hist, paths


def decode(model, hist, paths, z=None):
    n = len(hist)
    feats = torch.zeros((n, len(CELL_FEATURES), SIZE, SIZE))
    agent = torch.arange(n)
    xy, f, mask = waypoints_from_paths(paths, feats, agent, SIZE)
    cv = torch.from_numpy(cv_velocity_cells(hist)).float()
    z = torch.zeros((n, model.cfg.noise)) if z is None else z
    with torch.no_grad():
        traj, attn = model(torch.from_numpy(hist).float(), cv, agent, xy, f, mask, z)
    return traj, attn, xy, mask


def test_untrained_generator_is_constant_velocity_and_attention_sums_to_one():
    torch.manual_seed(0)
    model = TrajectoryGenerator(GeneratorConfig()).eval()
    hist, paths = straight_inputs(speed=0.5)
    paths[1, 3:] = -1  # plans of different lengths in one batch
    traj, attn, _, mask = decode(model, hist, paths)
    expect = 0.5 * np.arange(1, 13)
    np.testing.assert_allclose(traj[:, :, 0].numpy(), np.broadcast_to(expect, (3, 12)), atol=1e-5)
    np.testing.assert_allclose(attn.sum(-1).numpy(), 1.0, atol=1e-5)
    assert (attn[1, :, 3:] == 0).all()  # padded way-points get no weight
    assert attn.shape == (3, 12, mask.shape[1])


def test_trained_decoder_attends_to_waypoints_ahead():
    from forecaster.models.p2t.forecaster import DEFAULT_WEIGHTS, load_generator

    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("no trained generator weights")
    model, _, _ = load_generator()
    hist, paths = straight_inputs(n=2, speed=0.3, length=8)
    traj, attn, xy, _ = decode(model, hist, paths)
    attended_x = (attn * xy[:, None, :, 0]).sum(-1)  # [n, T] attention-weighted way-point x
    # the attended point moves forward along the path as the decoder advances ...
    assert (attended_x[:, -1] > attended_x[:, 0] + 0.5).all()
    # ... and it is ahead of the agent's start: the focus is on the way-points still to come
    assert (attended_x[:, -1] > 1.0).all()
    # the decoded trajectory follows the straight plan
    assert (traj[:, -1, 0] > 1.0).all() and (traj[:, :, 1].abs() < 1.0).all()


def test_cell_feature_maps_shape():
    crops = torch.zeros((2, 6, 100, 100), dtype=torch.uint8)
    crops[:, 5] = 255
    f = cell_feature_maps(crops, torch.zeros(2, SIZE, SIZE), torch.full((2, SIZE * SIZE), -np.log(SIZE * SIZE)), 4)
    assert f.shape == (2, len(CELL_FEATURES), SIZE, SIZE)
    assert torch.isfinite(f).all()


def test_kmeans_returns_k_modes_with_probabilities_summing_to_one():
    g = torch.Generator().manual_seed(0)
    x = torch.cat([torch.randn((4, 50, 24), generator=g) * 0.1 + c for c in (0.0, 5.0, -5.0)], dim=1).double()
    w = torch.ones(x.shape[:2], dtype=torch.float64)
    centres, prob, assign = kmeans(x, w, 20, iters=5)
    assert centres.shape == (4, 20, 24) and prob.shape == (4, 20) and assign.shape == (4, 150)
    np.testing.assert_allclose(prob.sum(1).numpy(), 1.0, atol=1e-9)
    assert (prob >= 0).all()
    # deterministic: same input, same output
    c2, p2, _ = kmeans(x.clone(), w, 20, iters=5)
    assert torch.equal(centres, c2) and torch.equal(prob, p2)
    # the three well separated groups each keep a third of the mass
    for c in (0.0, 5.0, -5.0):
        near = (centres.mean(-1) - c).abs() < 1.0
        np.testing.assert_allclose((prob * near).sum(1).numpy(), 1 / 3, atol=1e-9)


def test_kmeans_with_fewer_distinct_candidates_than_k():
    x = torch.zeros((2, 30, 4), dtype=torch.float64)
    x[:, 10:, 0] = 1.0  # only 2 distinct points, 1:2 mass
    centres, prob, _ = kmeans(x, torch.ones((2, 30), dtype=torch.float64), 5)
    assert centres.shape == (2, 5, 4)
    np.testing.assert_allclose(prob.sum(1).numpy(), 1.0)
    at_one = centres[..., 0] > 0.5
    np.testing.assert_allclose((prob * at_one).sum(1).numpy(), 2 / 3, atol=1e-9)
