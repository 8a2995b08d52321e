"""`forecaster show p2t --scene SCENE --sample N --out FILE.png`: the seed paper's Figure 2 row.

Panels (agent frame, heading to the right): (1) scene crop with the past (red) and true future
(white), (2) scene-based goal heatmap, (3) motion-based goal heatmap, (4) sampled goals on the
goal distribution, (5) scene-based reward, (6) motion-based reward, (7) state-visitation
frequencies (mean over the sampled goals), (8) roll-out paths, one per sampled goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from forecaster.models.p2t.dataset import build_grid_data
from forecaster.models.p2t.grid import cell_centres_local
from forecaster.models.p2t.planner import GridPlanner


def _agent(scene: str, sample: int, split: str, grid, data):
    from forecaster.data import load_scene_assets, load_split

    samples = load_split(split, data)
    idx = np.nonzero(samples.scene_id == scene)[0]
    if idx.size == 0:
        raise ValueError(f"scene {scene!r} has no {split} windows; scenes: {', '.join(samples.scenes)}")
    if not 0 <= sample < idx.size:
        raise ValueError(f"--sample must be in [0, {idx.size}) for {scene} ({split}), got {sample}")
    s = samples.select(idx[sample:sample + 1])
    a = load_scene_assets(scene, data)
    gd = build_grid_data(s.history_px, s.future_px, s.meters_per_pixel, s.scene_id, s.meta_id,
                         {scene: (a.image, a.walkable, a.ynet_mask)}, grid)
    return gd, int(s.meta_id[0]), s.history_m, a.context()


def show_figure(scene: str, sample: int, out: str | Path, split: str = "test", goal_weights=None, reward_weights=None,
                data=None, seed: int = 0, goals: int = 20) -> str:
    """Long because it lays out the paper's six-panel Figure 2 row; each panel is a few plotting calls."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    planner = GridPlanner(goal_weights, reward_weights)
    grid = planner.grid
    gd, meta, history_m, ctx = _agent(scene, sample, split, grid, data)
    plan = planner.plan(gd, goals=goals, rollouts=1, seed=seed, with_svf=True)  # the figure shows the svf
    crops, hist = torch.from_numpy(gd.crops), torch.from_numpy(gd.hist)
    with torch.no_grad():
        g_scene, g_motion = planner.goal_model.branches(crops, hist)
        r_scene, r_motion = planner.reward_model.branches(crops, hist)
    half = grid.size / 2.0
    ext = (-half, half, half, -half)  # x (cells ahead) to the right, y (agent's right) down
    rgb = gd.crops[0, 2::-1].transpose(1, 2, 0)

    def soft(m):
        m = m.flatten()
        p = torch.softmax(m, 0).view(grid.size, grid.size)
        return p.numpy()

    def tracks(ax, colour_future="white"):
        ax.plot(gd.hist[0, :, 0], gd.hist[0, :, 1], "-", color="red", lw=2)
        ax.plot(gd.fut[0, :, 0], gd.fut[0, :, 1], "-", color=colour_future, lw=2)

    centres = cell_centres_local(grid.size)
    panels = [
        ("scene, past (red), future (white)", rgb, None),
        ("scene goal heatmap", soft(g_scene[0]), "magma"),
        ("motion goal heatmap", soft(g_motion[0]), "magma"),
        ("sampled goals", plan.goal_logp[0].exp().view(grid.size, grid.size).numpy(), "magma"),
        ("scene reward", r_scene[0].numpy(), "viridis"),
        ("motion reward", r_motion[0].numpy(), "viridis"),
        ("state visitation", plan.svf[0].numpy(), "magma"),
        ("roll-out paths", rgb, None),
    ]
    from forecaster.models.p2t.forecaster import P2TForecaster

    try:  # the last panel needs the trajectory generator (part 2)
        forecaster = P2TForecaster(seed=seed)
    except FileNotFoundError:
        forecaster = None
    fig, axes = plt.subplots(1, 9 if forecaster else 8, figsize=(27 if forecaster else 24, 3.4))
    for ax, (title, img, cmap) in zip(axes, panels):
        ax.imshow(img, extent=ext, cmap=cmap, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    tracks(axes[0])
    g = plan.goals[0].numpy()
    axes[3].scatter(centres[g, 0], centres[g, 1], s=28, facecolors="none", edgecolors="cyan", lw=1.2)
    axes[3].plot(gd.fut[0, -1, 0], gd.fut[0, -1, 1], "w*", ms=9)
    for p in plan.paths[0, :, 0].numpy():
        cells = p[p >= 0]
        xy = centres[cells]
        jitter = np.random.default_rng(int(cells.sum())).normal(0, 0.06, 2)
        axes[7].plot(xy[:, 0] + jitter[0], xy[:, 1] + jitter[1], "-", color="deepskyblue", lw=1.2, alpha=0.8)
    tracks(axes[7])
    if forecaster is not None:
        from forecaster.models.p2t.show_generator import draw_predictions, predictions_in_agent_frame

        draw_predictions(axes[8], gd, *predictions_in_agent_frame(forecaster, gd, history_m, ctx), grid.size,
                         title="predicted trajectories (K=20, blue)")
    fig.suptitle(f"{scene} ({split}) sample {sample}, metaId {meta}; grid {grid.size}x{grid.size} cells of "
                 f"{gd.cell_px[0]:.0f} px", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return str(out)
