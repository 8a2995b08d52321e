"""Soft value iteration, visitation frequencies, path likelihoods and roll-outs on tiny hand-built MDPs."""

import numpy as np
import torch

from forecaster.models.p2t.mdp import (
    END, expert_visitation, path_actions, path_log_likelihood, rollout, soft_value_iteration, visitation_frequencies,
)

torch.set_num_threads(1)  # the machine is shared; tiny tensors gain nothing from threads


def test_corridor_optimal_path_is_straight():
    # 1 x 5 corridor, start at 0, goal at 4: the only sensible path goes right 4 times, then ends
    r = torch.full((1, 1, 5), -5.0)
    pol = soft_value_iteration(r, torch.tensor([4]))
    pi = pol.log_pi.exp()[0, :, 0]  # [5 actions, 5 cells]
    assert torch.all(pi[3, :4] > 0.99)  # right
    assert pi[END, 4] > 0.99
    assert torch.all(pi[:2].sum(0) < 1e-6)  # up/down are off the grid: never
    paths = rollout(pol, torch.tensor([0]), samples=8, max_len=8, generator=torch.Generator().manual_seed(0))
    assert paths[0, :, :5].tolist() == [[0, 1, 2, 3, 4]] * 8 and torch.all(paths[0, :, 5:] == -1)
    ll = path_log_likelihood(pol, torch.tensor([[0, 1, 2, 3, 4]]))
    assert float(ll) > -0.05


def test_detour_around_a_bad_cell():
    # 3 x 3 grid; start (1,0) -> goal (1,2); the centre cell is very costly: paths go round it
    r = torch.full((1, 3, 3), -6.0)  # costly steps: near-deterministic shortest detour
    r[0, 1, 1] = -60.0
    pol = soft_value_iteration(r, torch.tensor([5]))
    svf, absorbed = visitation_frequencies(pol, torch.tensor([3]), horizon=20)
    assert float(svf[0, 1, 1]) < 1e-3
    assert abs(float(svf[0, 0].sum() + svf[0, 2].sum()) - 3.0) < 1e-2  # 3 cells of the top or bottom row
    paths = rollout(pol, torch.tensor([3]), samples=50, max_len=10, generator=torch.Generator().manual_seed(1))
    for p in paths[0].tolist():
        cells = [c for c in p if c >= 0]
        assert cells[0] == 3 and cells[-1] == 5 and 4 not in cells and len(cells) == 5
    # top and bottom detours are symmetric
    assert abs(float(svf[0, 0, 1] - svf[0, 2, 1])) < 1e-4


def test_visitation_frequencies_sum_to_the_horizon_mass():
    g = torch.Generator().manual_seed(0)
    r = -torch.rand((6, 7, 7), generator=g) * 3
    goal = torch.randint(0, 49, (6,), generator=g)
    start = torch.randint(0, 49, (6,), generator=g)
    pol = soft_value_iteration(r, goal)
    for horizon in (5, 40):
        svf, absorbed = visitation_frequencies(pol, start, horizon)
        np.testing.assert_allclose((svf.sum((1, 2)) + absorbed).numpy(), horizon, rtol=1e-5)
        assert torch.all(svf >= 0)
    # the policy is a distribution in every cell
    np.testing.assert_allclose(pol.log_pi.exp().sum(1).numpy(), 1.0, rtol=1e-5)


def test_value_iteration_is_a_bellman_fixed_point_on_a_small_grid():
    g = torch.Generator().manual_seed(3)
    # rewards below -log(4): soft values converge (above it, the entropy of ever longer paths wins)
    r = -3.0 - torch.rand((2, 4, 4), generator=g)
    goal = torch.tensor([0, 15])
    v40 = soft_value_iteration(r, goal, steps=40).value
    v41 = soft_value_iteration(r, goal, steps=41).value
    assert torch.allclose(v40, v41, atol=1e-4)
    # reference: the Bellman backup written out cell by cell
    v = v40[1].numpy()
    for row in range(4):
        for col in range(4):
            qs = [0.99 * v[row + dr, col + dc] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                  if 0 <= row + dr < 4 and 0 <= col + dc < 4]
            if row * 4 + col == 15:
                qs.append(0.0)
            assert abs(v[row, col] - (r[1, row, col].item() + np.logaddexp.reduce(qs))) < 1e-3


def test_expert_visitation_and_actions():
    paths = torch.tensor([[4, 5, 8, -1], [0, 1, 2, 1]])  # 3x3 grid; second revisits cell 1
    svf = expert_visitation(paths, 3, 3)
    assert svf[0].flatten().tolist() == [0, 0, 0, 0, 1, 1, 0, 0, 1]
    assert svf[1].flatten().tolist() == [1, 2, 1, 0, 0, 0, 0, 0, 0]
    acts = path_actions(paths, 3)
    assert acts.tolist() == [[3, 1, END, -1], [3, 3, 2, END]]


def test_batched_goals_match_one_by_one():
    g = torch.Generator().manual_seed(5)
    r = -torch.rand((3, 5, 5), generator=g) - 0.1
    goals = torch.tensor([0, 12, 24])
    batched = soft_value_iteration(r, goals).log_pi
    for i in range(3):
        single = soft_value_iteration(r[i:i + 1], goals[i:i + 1]).log_pi
        assert torch.allclose(batched[i:i + 1], single, atol=1e-5)


def test_bench_reports_milliseconds_on_a_small_batch():
    from forecaster.models.p2t.bench import run_p2t_bench

    res = run_p2t_bench(repeats=1, agents=4, goals=2)
    assert res["agents"] == 4 and res["goals"] == 2
    assert all(res[k] > 0 for k in ("p2t_value_iteration_ms", "p2t_visitation_ms", "p2t_rollout_ms"))
