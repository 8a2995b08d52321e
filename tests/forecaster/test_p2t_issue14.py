"""Issue 14: the IRL gradient by hand, the constant-reward switch, one SceneContext in and out of the
loop, back-extrapolated short histories, the reward's translation-equivariant scene branch."""

import numpy as np
import pytest
import torch

from forecaster.models.p2t.grid import GridSpec, fill_history
from forecaster.models.p2t.reward import RewardModel, irl_loss

torch.set_num_threads(1)


def _grad(reward: torch.Tensor, path: list[int], start: int) -> torch.Tensor:
    r = reward.clone().requires_grad_(True)
    paths = torch.tensor([path])
    loss, _ = irl_loss(r, paths, paths[:, -1], start)
    loss.backward()
    return r.grad[0]


def test_irl_gradient_is_expected_minus_expert_visitation_by_hand():
    # 3 x 3, start (0,0) = cell 0, goal (1,1) = cell 4; only cells 0, 1, 3, 4 are cheap (-20 per step
    # makes every detour cost e^-40): two shortest paths 0-1-4 and 0-3-4, equally likely by symmetry.
    # Expected visitation: cell 0: 1, cells 1 and 3: 1/2 each, cell 4: 1 (then END). Expert path 0-1-4:
    # expert visitation 1 at cells 0, 1, 4. Gradient = expected - expert: +1/2 at cell 3, -1/2 at cell 1.
    r = torch.full((1, 3, 3), -200.0)
    for c in (0, 1, 3, 4):
        r[0, c // 3, c % 3] = -20.0
    hand = torch.zeros(3, 3)
    hand[0, 1], hand[1, 0] = -0.5, 0.5
    assert torch.allclose(_grad(r, [0, 1, 4], 0), hand, atol=1e-6)
    # the expert takes the straight corridor 3-4-5 while the reward makes the top row the only cheap way:
    # expected visits 3, 0, 1, 2, 5 once each; expert 3, 4, 5 -> +1 at 0, 1, 2, -1 at 4
    r = torch.full((1, 3, 3), -200.0)
    for c in (3, 0, 1, 2, 5):
        r[0, c // 3, c % 3] = -20.0
    hand = torch.zeros(3, 3)
    hand[0, :] = 1.0
    hand[1, 1] = -1.0
    assert torch.allclose(_grad(r, [3, 4, 5], 3), hand, atol=1e-6)


@torch.no_grad()
def test_reward_scene_branch_has_no_position_from_padding():
    # replicate padding: a uniform crop gives a spatially uniform scene map (zero padding gives a border pattern)
    grid = GridSpec(size=9, crop_per_cell=4)
    crops = torch.zeros((1, 6, 36, 36), dtype=torch.uint8)
    crops[:, 3] = crops[:, 5] = 255
    torch.manual_seed(0)
    flat = RewardModel(grid, "seg", 8, 8, padding="replicate", motion="bias").scene(crops)[0, 0]
    torch.manual_seed(0)
    zero = RewardModel(grid, "seg", 8, 8, padding="zeros", motion="bias").scene(crops)[0, 0]
    assert float(flat.std()) < 1e-5 < float(zero.std())
    hist = torch.randn(2, 8, 2)
    r = RewardModel(grid, "seg", 8, 8, padding="replicate", motion="bias")(crops.expand(2, -1, -1, -1), hist)
    assert float(r.std((1, 2)).max()) < 1e-5 and float(r.max()) <= 0.0  # motion: one value per agent


def test_fill_history_back_extrapolates_at_the_fitted_velocity():
    h = np.full((3, 8, 2), np.nan)
    h[0, 6:] = [[1.0, 0.0], [2.0, 0.5]]          # 2 points: velocity (1, 0.5) per step
    h[1, 3:] = np.arange(5)[:, None] * [1.0, 2.0]  # 5 points on a line
    h[2, 7] = [3.0, 4.0]                           # 1 point: held
    f = fill_history(h)
    assert np.allclose(f[0, :, 0], np.arange(-5, 3)) and np.allclose(f[0, :, 1], 0.5 * np.arange(-6, 2))
    assert np.allclose(f[1], np.arange(-3, 5)[:, None] * [1.0, 2.0])
    assert np.allclose(f[2], [3.0, 4.0])


def test_constant_reward_switch_changes_the_plans(sdd_root):
    from forecaster.data import load_split
    from forecaster.data.scenes import scene_context
    from forecaster.models.p2t.fast import CONSTANT_REWARD
    from forecaster.models.p2t.forecaster import P2TForecaster

    s = load_split("val", sdd_root)
    idx = np.nonzero(s.scene_id == s.scene_id[0])[0][:8]
    ctx = scene_context(str(s.scene_id[0]), sdd_root)
    learned = P2TForecaster(rollouts=40, goals=10)
    const = P2TForecaster(rollouts=40, goals=10, ablation="constant_reward")
    gd, _ = learned.grid_data(s.history_m[idx], ctx)
    crops, hist = torch.from_numpy(gd.crops), torch.from_numpy(gd.hist)
    with torch.no_grad():
        f_l, _, r_l = learned._fast_planner.features(crops, hist, False)
        f_c, _, r_c = const._fast_planner.features(crops, hist, False, "constant_reward")
    assert torch.all(r_c == CONSTANT_REWARD) and float((r_l - CONSTANT_REWARD).abs().max()) > 0.1
    args = (crops, hist, False, 10, 4)
    p_l = learned._fast_planner.plan(*args, torch.Generator().manual_seed(0), None)[1]
    p_c = const._fast_planner.plan(*args, torch.Generator().manual_seed(0), None, ablation="constant_reward")[1]
    assert not torch.equal(p_l, p_c)
    a = learned.predict(s.history_m[idx], ctx).trajectories
    b = const.predict(s.history_m[idx], ctx).trajectories
    assert np.abs(a - b).max() > 0.05  # metres


def test_loop_and_eval_scene_context_are_equal(sdd_root):
    from forecaster.data.scenes import load_scene_assets, scene_context
    from testbed.world.scene import load_scene

    loop = load_scene("hyang_0", sdd_root).context()
    ev = scene_context("hyang_0", sdd_root)
    ref = load_scene_assets("hyang_0", sdd_root).context()
    for c in (loop, ev):
        assert c.scene_id == ref.scene_id and c.meters_per_pixel == ref.meters_per_pixel
        for name in ("image", "walkable", "semantic"):
            assert getattr(ref, name) is not None
            assert np.array_equal(getattr(c, name), getattr(ref, name)), name
    syn = load_scene("synthetic").context()
    assert syn.image is None and syn.semantic is None and syn.walkable.all()


def test_committed_checkpoints_embed_the_pipeline_config_and_full_history():
    from forecaster.models.p2t.pipeline import load_pipeline_config, stage_config
    from forecaster.models.p2t.train import WEIGHTS_DIR
    from forecaster.models.p2t.train_generator import normalised_train_config

    cfg = load_pipeline_config()
    for stage in ("goal", "reward", "generator_stage12", "generator_stage3", "generator_classes"):
        path = WEIGHTS_DIR / cfg[stage]["file"]
        assert path.stat().st_size < 20e6, path
        ck = torch.load(path, map_location="cpu", weights_only=False)
        sc = stage_config(stage, cfg[stage], WEIGHTS_DIR)
        saved = normalised_train_config(ck["train_config"]) if stage.startswith("generator") else ck["train_config"]
        assert saved == sc.as_dict(), stage
        epochs = getattr(sc, "epochs", None) or (sc.ft_epochs if sc.init else sc.pre_epochs + sc.ft_epochs)
        assert len(ck["history"]) == epochs, stage
    gen = torch.load(WEIGHTS_DIR / "p2t_generator.pt", map_location="cpu", weights_only=False)
    assert [c["file"] for c in gen["init_chain"]] == ["p2t_generator_stage12.pt"] and len(gen["init_chain"][0]["history"]) == 8
    cls = torch.load(WEIGHTS_DIR / "p2t_generator_classes.pt", map_location="cpu", weights_only=False)
    assert [c["file"] for c in cls["init_chain"]] == ["p2t_generator_stage12.pt", "p2t_generator.pt"]
    assert cls["config"]["classes"] == 6 and all("val_classes" in h for h in cls["history"])


def test_ablate_cli_json_rows(sdd_root, tmp_path, capsys):
    import json

    from forecaster.cli import main

    out = tmp_path / "abl.json"
    assert main(["ablate", "p2t", "--split", "val", "--n", "12", "--variants", "p2t", "const-reward",
                 "--data", str(sdd_root), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["model"] for r in rows] == ["p2t", "const-reward", "cv-noise"]
    assert main(["eval", "--model", "cv", "--split", "val", "--data", str(sdd_root), "--json", str(tmp_path / "e.json")]) == 0
    keys = set(json.loads((tmp_path / "e.json").read_text())[0])
    assert all(set(r) == keys and r["samples"] == 12 for r in rows)


def test_log_partition_counts_paths_by_hand():
    # 2 x 2 grid, reward -1 per cell, start 0, at most 2 moves: Z(0) = e^-1 (stay) + 2 e^-3 (out and
    # back), Z(1) = Z(2) = e^-2, Z(3) = 2 e^-3 (via 1 or via 2)
    import math

    from forecaster.models.p2t.mdp import log_partition_from

    z = log_partition_from(torch.full((1, 2, 2), -1.0), 0, steps=2).exp()[0]
    hand = torch.tensor([math.exp(-1) + 2 * math.exp(-3), math.exp(-2), math.exp(-2), 2 * math.exp(-3)])
    assert torch.allclose(z, hand, rtol=1e-5)
