"""Model-card figures of part 1 (goal model, planner), computed on one split.

    python -m forecaster.models.p2t.report --split test --json out.json

* Goal model: mean NLL of the true goal cell and best-of-20 distance (px) between sampled goal
  cell centres and the true goal, beside the CV heuristic heatmap (Gaussian around the CV
  endpoint; its width fitted on val separately for each figure).
* Planner: mean log-likelihood of expert paths under the learned goal-conditioned policy vs a
  uniform-reward policy (constant reward fitted on val); the share of roll-out cells on walkable
  ground (Luna segmentation) vs the share of cv-noise sample points (and of the true futures).
Every fitted constant comes from the validation split; the split argument only scores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from forecaster.models.p2t.dataset import GridData, load_grid_data
from forecaster.models.p2t.goal import best_of_k_distance, cv_heatmap, goal_nll, sample_goals
from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.mdp import path_log_likelihood, soft_value_iteration
from forecaster.models.p2t.planner import GridPlanner, uniform_policy
from forecaster.models.p2t.reward import path_goals
from forecaster.models.p2t.train import reward_subset

SIGMAS = (0.5, 0.6, 0.75, 0.9, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
UNIFORM_REWARDS = (-0.01, -0.1, -0.3, -0.5, -1.0, -2.0, -2.5, -3.0, -3.5, -4.0, -5.0, -8.0)
K = 20


def heuristic_figures(gd: GridData, grid: GridSpec, sigma: float, seed: int = 0) -> tuple[float, float]:
    """(mean NLL, mean best-of-20 px) of the CV heatmap with width ``sigma`` (cells)."""
    lp = torch.from_numpy(cv_heatmap(gd.hist.astype(float), grid, sigma)).float()
    nll = float(goal_nll(lp, torch.from_numpy(gd.goal)).mean())
    goals = sample_goals(lp, K, torch.Generator().manual_seed(seed)).numpy()
    return nll, float(best_of_k_distance(goals, gd.fut[:, -1], grid.size, gd.cell_px).mean())


@torch.no_grad()
def best_of_k_seeds(log_prob: torch.Tensor, gd: GridData, grid: GridSpec, seeds=range(5)) -> tuple[float, float]:
    """(mean, std over sampling seeds) of the mean best-of-20 distance in px, for a heatmap [N, cells]."""
    vals = []
    for seed in seeds:
        goals = sample_goals(log_prob, K, torch.Generator().manual_seed(1000 + seed)).numpy()
        vals.append(best_of_k_distance(goals, gd.fut[:, -1], grid.size, gd.cell_px).mean())
    return float(np.mean(vals)), float(np.std(vals))


def fit_heuristic(val: GridData, grid: GridSpec) -> dict:
    """Widths minimising val NLL and val best-of-20 (grid search over ``SIGMAS``)."""
    res = {s: heuristic_figures(val, grid, s) for s in SIGMAS}
    return {"sigma_nll": min(res, key=lambda s: res[s][0]), "sigma_best": min(res, key=lambda s: res[s][1]),
            "val": {str(s): {"nll": v[0], "best_of_20_px": v[1]} for s, v in res.items()}}


@torch.no_grad()
def expert_ll_uniform(gd: GridData, grid: GridSpec, value: float) -> float:
    idx = reward_subset(gd)
    paths = torch.from_numpy(gd.paths[idx])
    pol = uniform_policy(len(idx), grid.size, path_goals(paths), value)
    return float(path_log_likelihood(pol, paths).mean())


def fit_uniform_reward(val: GridData, grid: GridSpec) -> dict:
    res = {v: expert_ll_uniform(val, grid, v) for v in UNIFORM_REWARDS}
    return {"reward": max(res, key=res.get), "val": {str(k): v for k, v in res.items()}}


def walkable_share(points_px: np.ndarray, scene_id: np.ndarray, masks: dict[str, np.ndarray]) -> float:
    """Share of finite points [N, ..., 2] (pixels) on walkable ground; outside the image = not walkable."""
    on, total = 0, 0
    for sc in np.unique(scene_id):
        pts = points_px[scene_id == sc].reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(1)]
        m = masks[sc]
        col, row = np.floor(pts[:, 0]).astype(int), np.floor(pts[:, 1]).astype(int)
        inside = (col >= 0) & (col < m.shape[1]) & (row >= 0) & (row < m.shape[0])
        on += int(m[row[inside], col[inside]].sum())
        total += len(pts)
    return on / max(total, 1)


@torch.no_grad()
def learned_figures(planner: GridPlanner, gd: GridData, seed: int = 0, batch: int = 256) -> dict:
    """Goal NLL, best-of-20, expert-path LL, roll-out cells (world px) for every agent of ``gd``."""
    grid = planner.grid
    nll, best, rollout_px = [], [], []
    for s in range(0, len(gd), batch):
        sub = gd.select(np.arange(s, min(s + batch, len(gd))))
        plan = planner.plan(sub, goals=K, rollouts=1, seed=seed + s, with_svf=False)
        nll.append(goal_nll(plan.goal_logp, torch.from_numpy(sub.goal)).numpy())
        best.append(best_of_k_distance(plan.goals.numpy(), sub.fut[:, -1], grid.size, sub.cell_px))
        px = plan.paths_px[:, :, 0, 1:]  # drop the start cell (the agent's current position)
        rollout_px.append(px.reshape(len(sub), -1, 2))
    idx = reward_subset(gd)
    lls = []
    for s in range(0, len(idx), batch):
        b = idx[s:s + batch]
        paths = torch.from_numpy(gd.paths[b])
        reward = planner.reward_model(torch.from_numpy(gd.crops[b]), torch.from_numpy(gd.hist[b]))
        lls.append(path_log_likelihood(soft_value_iteration(reward, path_goals(paths)), paths).numpy())
    width = max(r.shape[1] for r in rollout_px)
    pts = np.full((len(gd), width, 2), np.nan)
    o = 0
    for r in rollout_px:
        pts[o:o + len(r), :r.shape[1]] = r
        o += len(r)
    return {"nll": float(np.concatenate(nll).mean()), "best_of_20_px": float(np.concatenate(best).mean()),
            "expert_ll": float(np.concatenate(lls).mean()), "rollout_px": pts}


def cv_noise_points_px(split: str, data=None) -> tuple[np.ndarray, np.ndarray]:
    """(cv-noise K=20 sample points [N, 20, 12, 2] px, true futures [N, 12, 2] px) of a split."""
    from forecaster.data import load_split
    from forecaster.evaluate import build_forecaster, predict_samples

    samples = load_split(split, data)
    traj, _ = predict_samples(build_forecaster("cv-noise", k=K), samples, data)
    return traj, samples.future_px


def run_report(split: str = "test", goal_weights=None, reward_weights=None, data=None, seed: int = 0) -> dict:
    from forecaster.data import load_scene_assets, load_split

    t0 = time.perf_counter()
    planner = GridPlanner(goal_weights, reward_weights)
    grid = planner.grid
    val = load_grid_data("val", grid, data)
    gd = load_grid_data(split, grid, data)
    heur = fit_heuristic(val, grid)
    unif = fit_uniform_reward(val, grid)
    h_nll = heuristic_figures(gd, grid, heur["sigma_nll"], seed)[0]
    h_best = heuristic_figures(gd, grid, heur["sigma_best"], seed)[1]
    learned = learned_figures(planner, gd, seed)
    with torch.no_grad():
        lp = torch.cat([planner.goal_model(torch.from_numpy(gd.crops[i:i + 512]), torch.from_numpy(gd.hist[i:i + 512]))
                        for i in range(0, len(gd), 512)])
    seeds_learned = best_of_k_seeds(lp, gd, grid)
    seeds_heur = best_of_k_seeds(torch.from_numpy(cv_heatmap(gd.hist.astype(float), grid, heur["sigma_best"])).float(), gd, grid)
    masks = {sc: load_scene_assets(sc, data).walkable for sc in np.unique(gd.scene_id)}
    cvn, fut = cv_noise_points_px(split, data)
    if not np.array_equal(load_split(split, data).meta_id, gd.meta_id):
        raise RuntimeError(f"p2t cache of {split} is out of order with the split; delete {load_grid_data.__module__} cache")
    out = {
        "split": split, "agents": len(gd), "grid": grid.as_dict(),
        "goal_weights": str(goal_weights or "default"), "reward_weights": str(reward_weights or "default"),
        "goal": {
            "learned": {"nll": learned["nll"], "best_of_20_px": learned["best_of_20_px"],
                        "best_of_20_px_5_seeds_mean_std": seeds_learned},
            "cv_heuristic": {"nll": h_nll, "best_of_20_px": h_best, "best_of_20_px_5_seeds_mean_std": seeds_heur,
                             "sigma_cells_nll": heur["sigma_nll"],
                             "sigma_cells_best": heur["sigma_best"]},
        },
        "planner": {
            "expert_ll_learned": learned["expert_ll"], "expert_ll_uniform": expert_ll_uniform(gd, grid, unif["reward"]),
            "uniform_reward": unif["reward"], "expert_paths": int(len(reward_subset(gd))),
            "walkable_share_rollouts": walkable_share(learned["rollout_px"], gd.scene_id, masks),
            "walkable_share_cv_noise": walkable_share(cvn, gd.scene_id, masks),
            "walkable_share_true_future": walkable_share(fut, gd.scene_id, masks),
        },
        "fitted_on_val": {"cv_heuristic": heur, "uniform_reward": unif},
        "wall_s": time.perf_counter() - t0,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m forecaster.models.p2t.report", description=__doc__.splitlines()[0])
    p.add_argument("--split", choices=("val", "test"), default="test")
    p.add_argument("--goal-weights", default=None)
    p.add_argument("--reward-weights", default=None)
    p.add_argument("--data", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    res = run_report(args.split, args.goal_weights, args.reward_weights, args.data, args.seed)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        open(args.json, "w").write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
