"""p2t on real SDD data (skips without it): crops and targets of real agents, committed weights, planner paths."""

import numpy as np
import pytest
import torch

from forecaster.models.p2t.dataset import build_grid_data
from forecaster.models.p2t.goal import goal_nll
from forecaster.models.p2t.grid import GridSpec, local_to_cell, world_to_local
from forecaster.models.p2t.train import default_weights

torch.set_num_threads(1)
pytestmark = pytest.mark.sdd


@pytest.fixture(scope="module")
def real(sdd_root):
    from forecaster.data import load_scene_assets, load_split

    s = load_split("val", sdd_root)
    s = s.select(np.nonzero(s.scene_id == "gates_1")[0][:40])
    a = load_scene_assets("gates_1", sdd_root)
    grid = GridSpec()
    gd = build_grid_data(s.history_px, s.future_px, s.meters_per_pixel, s.scene_id, s.meta_id,
                         {"gates_1": (a.image, a.walkable, a.ynet_mask)}, grid)
    return s, a, grid, gd


def test_real_crops_and_targets(real):
    s, a, grid, gd = real
    # the goal cell is the cell of the last future point, in the heading-aligned frame
    loc = world_to_local(s.future_px[:, -1:], gd.origin_px, gd.heading)
    row, col = local_to_cell(loc[:, 0], grid.size, 40.0)
    inside = (row >= 0) & (row < 25) & (col >= 0) & (col < 25)
    np.testing.assert_array_equal(gd.goal[inside], (row * 25 + col)[inside])
    # the crop centre is the agent's own position: inside the image, and mostly on walkable ground / label 1-5
    c = grid.crop_size // 2
    assert np.all(gd.crops[:, 5, c, c] == 255)
    own = a.walkable[s.history_px[:, -1, 1].astype(int), s.history_px[:, -1, 0].astype(int)]
    assert (gd.crops[:, 3, c, c] > 127).mean() > 0.7 and own.mean() > 0.7
    assert set(np.unique(gd.crops[:, 4, c, c])) <= {1, 2, 3, 4, 5}
    # expert paths start at the centre and are 4-connected
    for p in gd.paths:
        p = p[p >= 0]
        assert p[0] == grid.centre_index
        d = np.abs(np.diff(np.stack([p // 25, p % 25], 1), axis=0)).sum(1)
        assert np.all(d == 1)


def test_committed_weights_plan_on_real_agents(real):
    if not (default_weights("goal").is_file() and default_weights("reward").is_file()):
        pytest.skip("committed p2t weights not present")
    from forecaster.models.p2t.planner import GridPlanner

    s, a, grid, gd = real
    planner = GridPlanner()
    plan = planner.plan(gd, goals=5, rollouts=2, seed=0)
    nll = goal_nll(plan.goal_logp, torch.from_numpy(gd.goal)).mean()
    assert float(nll) < np.log(grid.cells) - 2.0  # far better than a uniform heatmap
    assert plan.paths.shape == (40, 5, 2, 40) and torch.all(plan.paths[..., 0] == grid.centre_index)
    ends = [p[p >= 0][-1] for p in plan.paths.reshape(-1, 40).numpy()]
    assert np.mean(np.array(ends) == plan.goals.repeat_interleave(2, 1).reshape(-1).numpy()) > 0.9
    assert np.isfinite(plan.paths_px[..., 0, :]).all()


def test_show_writes_the_figure_and_errors_are_one_line(sdd_root, tmp_path, capsys):
    if not (default_weights("goal").is_file() and default_weights("reward").is_file()):
        pytest.skip("committed p2t weights not present")
    from forecaster.cli import main

    out = tmp_path / "row.png"
    assert main(["show", "p2t", "--scene", "quad_0", "--sample", "2", "--out", str(out), "--data", str(sdd_root)]) == 0
    assert out.stat().st_size > 10_000
    assert main(["show", "p2t", "--scene", "quad_0", "--sample", "100000", "--out", str(out), "--data", str(sdd_root)]) == 2
    assert "--sample must be in" in capsys.readouterr().err
