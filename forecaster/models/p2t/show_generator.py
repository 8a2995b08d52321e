"""The last panel of the seed paper's Figure 2: the K = 20 predicted trajectories (blue) over the scene.

:func:`draw_predictions` draws into a given matplotlib axis in the agent frame used by
:mod:`forecaster.models.p2t.show` (cells, heading to the right, extent ``±size/2``), so it can
be appended as a 9th panel there; :func:`show_predictions` writes a one-panel PNG on its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from forecaster.models.p2t.grid import world_to_local


def predictions_in_agent_frame(forecaster, gd, history_m: np.ndarray, scene) -> tuple[np.ndarray, np.ndarray]:
    """(modes [K, 12, 2] in the agent frame of ``gd`` (cells), probabilities [K]) of one agent."""
    pred = forecaster.predict(history_m, scene)
    px = pred.trajectories[0] / float(scene.meters_per_pixel)
    local = world_to_local(px[None], gd.origin_px[:1], gd.heading[:1])[0] / gd.cell_px[0]
    return local, pred.probabilities[0]


def draw_predictions(ax, gd, modes_cells: np.ndarray, prob: np.ndarray, grid_size: int,
                     title: str = "20 predicted trajectories") -> None:
    """Crop of agent 0 of ``gd`` with the past (red), true future (white) and the K modes (blue, width ~ probability)."""
    half = grid_size / 2.0
    rgb = gd.crops[0, 2::-1].transpose(1, 2, 0)
    ax.imshow(rgb, extent=(-half, half, half, -half), interpolation="nearest")
    w = 0.6 + 2.4 * prob / max(prob.max(), 1e-9)
    for k in np.argsort(prob):
        xy = np.vstack([[0.0, 0.0], modes_cells[k]])
        ax.plot(xy[:, 0], xy[:, 1], "-", color="dodgerblue", lw=w[k], alpha=0.9)
    ax.plot(gd.hist[0, :, 0], gd.hist[0, :, 1], "-", color="red", lw=2)
    if np.any(gd.fut[0]):
        ax.plot(np.r_[0.0, gd.fut[0, :, 0]], np.r_[0.0, gd.fut[0, :, 1]], "-", color="white", lw=2)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def show_predictions(scene: str, sample: int, out: str | Path, split: str = "test", data=None, seed: int = 0,
                     forecaster=None, zoom: float | None = 8.0) -> str:
    """One-panel PNG of the K=20 ``p2t`` predictions for one agent (the Figure 2 last panel)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from forecaster.data import load_scene_assets, load_split
    from forecaster.models.p2t.dataset import build_grid_data
    from forecaster.models.p2t.forecaster import P2TForecaster

    f = forecaster or P2TForecaster(seed=seed)
    samples = load_split(split, data)
    idx = np.nonzero(samples.scene_id == scene)[0]
    if not 0 <= sample < idx.size:
        raise ValueError(f"--sample must be in [0, {idx.size}) for {scene} ({split}), got {sample}")
    s = samples.select(idx[sample:sample + 1])
    a = load_scene_assets(scene, data)
    gd = build_grid_data(s.history_px, s.future_px, s.meters_per_pixel, s.scene_id, s.meta_id,
                         {scene: (a.image, a.walkable, a.ynet_mask)}, f.grid)
    modes, prob = predictions_in_agent_frame(f, gd, s.history_m, a.context())
    fig, ax = plt.subplots(1, 1, figsize=(4, 4))
    draw_predictions(ax, gd, modes, prob, f.grid.size)
    if zoom:
        ax.set_xlim(-zoom / 2, zoom)
        ax.set_ylim(zoom * 0.75, -zoom * 0.75)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return str(out)
