"""Goal / reward models on tiny synthetic inputs: a few training steps lower the loss; flips are consistent."""

import numpy as np
import torch

from forecaster.models.p2t.dataset import build_grid_data
from forecaster.models.p2t.goal import cv_heatmap, goal_nll
from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.mdp import soft_value_iteration
from forecaster.models.p2t.reward import path_goals
from forecaster.models.p2t.train import build_model, flip_rows, step_loss, to_tensors

torch.set_num_threads(1)  # the machine is shared; tiny tensors gain nothing from threads

GRID = GridSpec(size=9, cell_px=20.0, crop_per_cell=2, orientations=8, distances=7)


def synthetic_data(n=24, seed=0):
    """Agents walking straight at random speeds and headings over a striped synthetic scene."""
    rng = np.random.default_rng(seed)
    t = np.arange(20.0)
    start = rng.uniform(150, 350, (n, 2))
    ang = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(0.0, 8.0, n)
    turn = rng.choice([-0.05, 0.0, 0.05], n)
    a = ang[:, None] + turn[:, None] * np.clip(t - 7, 0, None)[None]
    xy = start[:, None] + np.cumsum(np.stack([np.cos(a), np.sin(a)], -1) * speed[:, None, None], axis=1)
    img = np.zeros((500, 500, 3), np.uint8)
    img[:, ::40] = 200
    walk = np.ones((500, 500), bool)
    walk[200:260, 200:260] = False
    ynet = np.where(walk, 1, 2).astype(np.uint8)
    return build_grid_data(xy[:, :8], xy[:, 8:], np.full(n, 0.04), np.array(["syn"] * n), np.arange(n),
                           {"syn": (img, walk, ynet)}, GRID)


def _train_steps(kind, steps=25, lr=3e-3):
    torch.manual_seed(0)
    gd = synthetic_data()
    idx = np.arange(len(gd)) if kind == "goal" else np.nonzero(gd.path_len >= 2)[0]
    batch = to_tensors(gd, idx)
    model = build_model(kind, GRID, "both", width=8, hidden=16)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    metric = []
    for _ in range(steps):
        loss, info = step_loss(model, kind, batch, GRID)
        opt.zero_grad()
        loss.backward()
        opt.step()
        metric.append(info["nll"] if kind == "goal" else -info["expert_ll"])
    return metric


def test_goal_training_step_lowers_the_loss():
    m = _train_steps("goal")
    assert m[-1] < m[0] - 0.3


def test_reward_training_raises_expert_likelihood():
    m = _train_steps("reward")
    assert m[-1] < m[0] - 0.3  # negative expert log-likelihood goes down


def test_irl_gradient_is_svf_difference():
    gd = synthetic_data(6)
    b = to_tensors(gd, np.nonzero(gd.path_len >= 2)[0])
    reward = -torch.rand((len(b["goal"]), 9, 9)) - 1.0
    reward.requires_grad_(True)
    from forecaster.models.p2t.mdp import expert_visitation, visitation_frequencies
    from forecaster.models.p2t.reward import irl_loss

    loss, _ = irl_loss(reward, b["paths"], path_goals(b["paths"]), GRID.centre_index)
    loss.backward()
    pol = soft_value_iteration(reward.detach(), path_goals(b["paths"]))
    svf, _ = visitation_frequencies(pol, torch.full((len(b["goal"]),), GRID.centre_index))
    expected = (svf - expert_visitation(b["paths"], 9, 9)) / len(b["goal"])
    assert torch.allclose(reward.grad, expected, atol=1e-6)


def test_flip_is_an_involution_and_matches_mirrored_data():
    gd = synthetic_data(8, seed=2)
    b = to_tensors(gd, np.arange(8))
    all_rows = torch.ones(8, dtype=torch.bool)
    back = flip_rows(flip_rows(b, all_rows, 9), all_rows, 9)
    for k in b:
        assert torch.equal(back[k], b[k])
    # mirrored tracks (y -> -y about the agent's heading axis) give the flipped goal cells
    f = flip_rows(b, all_rows, 9)
    mirrored = gd.fut.copy()
    mirrored[..., 1] *= -1
    row = np.floor(mirrored[:, -1, 1] + 4.5).clip(0, 8)
    col = np.floor(mirrored[:, -1, 0] + 4.5).clip(0, 8)
    off_boundary = np.abs(np.mod(mirrored[:, -1, 1] + 4.5, 1.0)) > 1e-6
    np.testing.assert_array_equal((row * 9 + col)[off_boundary], f["goal"].numpy()[off_boundary])


def test_cv_heatmap_peaks_at_the_cv_endpoint():
    hist = np.stack([np.stack([np.arange(-7.0, 1.0) * 0.25, np.zeros(8)], -1)])  # 0.25 cells / step ahead
    lp = cv_heatmap(hist, GRID, 0.8)
    np.testing.assert_allclose(np.exp(lp).sum(), 1.0)
    assert int(np.argmax(lp[0])) == 4 * 9 + 7  # 12 steps * 0.25 = 3 cells ahead of the centre column 4
    assert float(goal_nll(torch.tensor(lp), torch.tensor([4 * 9 + 7]))) < float(goal_nll(torch.tensor(lp), torch.tensor([0])))
