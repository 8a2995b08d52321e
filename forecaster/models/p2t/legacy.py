"""FROZEN COPY of the ``p2t`` inference path as it was before issue 15 (the speed-up), kept ONLY so
that ``forecaster bench --p2t`` can time old against new in the same run and the tests can check
that the fast path gives the same output. Do not optimise or "fix" this module; do not use it
anywhere else. It shares the trained modules (weights) of a :class:`P2TForecaster` and uses only
their unchanged methods (``SceneMotionModel.forward``, ``TrajectoryGenerator.forward``); every
function the speed-up rewrote is copied here verbatim (value iteration, planner glue, k-means, the
per-chunk candidate sampler and ``predict``); the helpers it did not change (``_lse4``,
``_end_term``, ``_propagate``, roll-outs, visitation, farthest-point init) are imported, not copied.
"""

from __future__ import annotations

import numpy as np
import torch

from forecaster.api import Prediction
from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from forecaster.models.baselines import fit_velocity
from forecaster.models.p2t.dataset import build_grid_data
from forecaster.models.p2t.generator import MAX_WAYPOINTS, cell_feature_maps, waypoints_from_paths
from forecaster.models.p2t.goal import sample_goals
from forecaster.models.p2t.grid import local_to_world, rotation
from forecaster.models.p2t.kmeans import farthest_point_init
from forecaster.models.p2t.mdp import (
    END, GAMMA, N_ACTIONS, NEG, VI_STEPS, Policy, _end_term, _lse4, _propagate, rollout, visitation_frequencies,
)

# -- mdp.py (before) ------------------------------------------------------------------------------


def soft_value_iteration(reward, goal, steps=VI_STEPS, gamma=GAMMA):
    with torch.no_grad():
        r = reward.detach()
        b, h, w = r.shape
        goal = goal.to(r.device)
        rows = torch.arange(b, device=r.device)
        buf = torch.full((b, h + 2, w + 2), NEG, dtype=r.dtype, device=r.device)
        inner = buf[:, 1:-1, 1:-1]
        v = torch.full_like(r, NEG)
        for _ in range(steps):
            inner.copy_(v).mul_(gamma)
            lse = _lse4(buf).view(b, h * w)
            lse[rows, goal] = torch.logaddexp(lse[rows, goal], torch.zeros((), dtype=r.dtype))
            v = lse.view(b, h, w).add_(r)
            v.masked_fill_(v < NEG / 2, NEG)
        inner.copy_(v).mul_(gamma)
        q = r[:, None] + torch.cat((torch.stack((buf[:, :-2, 1:-1], buf[:, 2:, 1:-1], buf[:, 1:-1, :-2], buf[:, 1:-1, 2:]), 1),
                                    _end_term(r.shape, goal, r.dtype, r.device)), dim=1)
        log_pi = q - v[:, None]
        log_pi = torch.where(q <= NEG / 2, torch.full_like(q, NEG), log_pi)
        log_pi = log_pi - torch.logsumexp(log_pi, dim=1, keepdim=True)
    return Policy(log_pi, v, goal)


# -- kmeans.py (before) ---------------------------------------------------------------------------


def kmeans(x, w, k, iters=5):
    a, m, dim = x.shape
    w = w.to(x.dtype)
    rows = torch.arange(a)
    c = x[rows[:, None], farthest_point_init(x, w, k)]
    assign = torch.zeros((a, m), dtype=torch.long)
    for it in range(iters + 1):
        d = torch.cdist(x, c)
        assign = torch.argmin(d, dim=2)
        if it == iters:
            break
        onehot = torch.nn.functional.one_hot(assign, k).to(x.dtype) * w[..., None]
        mass = onehot.sum(1)
        sums = torch.einsum("amk,amd->akd", onehot, x)
        c = torch.where(mass[..., None] > 0, sums / mass.clamp(min=1e-12)[..., None], c)
    onehot = torch.nn.functional.one_hot(assign, k).to(x.dtype) * w[..., None]
    mass = onehot.sum(1)
    same = (torch.cdist(c, c) < 1e-9).to(x.dtype)
    shared = torch.einsum("aij,aj->ai", same, mass) / same.sum(-1)
    prob = shared / shared.sum(1, keepdim=True).clamp(min=1e-12)
    return c, prob, assign


# -- plans.py: PlannerModels.features / plan (before) ---------------------------------------------


@torch.no_grad()
def planner_features(planner, crops, hist):
    logp = planner.goal_model(crops, hist)
    reward = planner.reward_model(crops, hist)
    return cell_feature_maps(crops, reward, logp, planner.grid.crop_per_cell), logp, reward


@torch.no_grad()
def planner_plan(planner, gd, goals, rollouts, generator, chunk=128, max_len=MAX_WAYPOINTS):
    feats, paths, gl = [], [], []
    size = planner.grid.size
    for s in range(0, len(gd), chunk):
        crops = torch.from_numpy(gd.crops[s:s + chunk])
        hist = torch.from_numpy(gd.hist[s:s + chunk])
        b = len(crops)
        f, logp, reward = planner_features(planner, crops, hist)
        g = sample_goals(logp, goals, generator)
        pair = (torch.arange(b)[:, None] * size * size + g).reshape(-1)
        uniq, inv = torch.unique(pair, return_inverse=True)
        pol = soft_value_iteration(reward[uniq // (size * size)], uniq % (size * size))
        policy = Policy(pol.log_pi[inv], pol.value[inv], pol.goal[inv])
        start = torch.full((b * goals,), planner.grid.centre_index, dtype=torch.long)
        p = rollout(policy, start, rollouts, max_len, generator).view(b, goals * rollouts, max_len)
        feats.append(f)
        paths.append(p)
        gl.append(g.repeat_interleave(rollouts, 1))
    return torch.cat(feats), torch.cat(paths), torch.cat(gl)


# -- forecaster.py: P2TForecaster.sample_candidates / predict (before) ----------------------------


@torch.no_grad()
def sample_candidates(f, gd, cv_cells, gen):
    per_goal = -(-f.rollouts // f.goals)
    m = f.rollouts
    out = []
    size = f.grid.size
    for s in range(0, len(gd), f.chunk):
        sub = gd.select(np.arange(s, min(s + f.chunk, len(gd))))
        feats, paths, _ = planner_plan(f.planner, sub, f.goals, per_goal, gen, chunk=f.chunk)
        paths = paths[:, :m]
        b = len(sub)
        agent = torch.arange(b).repeat_interleave(m)
        xy, feat, mask = waypoints_from_paths(paths.reshape(b * m, -1), feats, agent, size)
        z = torch.randn((b * m, f.generator.cfg.noise), generator=gen) * f.noise_scale
        traj, _ = f.generator(torch.from_numpy(sub.hist), torch.from_numpy(cv_cells[s:s + b]).float(), agent,
                              xy, feat, mask, z)
        out.append(traj.view(b, m, HORIZON_STEPS, 2))
    return torch.cat(out) if out else torch.zeros((0, m, HORIZON_STEPS, 2))


def legacy_grid_data(f, history_m, scene):
    from forecaster.models.p2t.dataset import NEUTRAL_METERS_PER_PIXEL, neutral_grid_data

    mpp = float(scene.meters_per_pixel) if scene is not None else NEUTRAL_METERS_PER_PIXEL
    hist_px = history_m / mpp
    n = len(hist_px)
    if scene is None or scene.image is None:
        return neutral_grid_data(hist_px, mpp, f.grid), mpp
    sid = scene.scene_id
    gd = build_grid_data(hist_px, None, np.full(n, mpp), np.array([sid] * n), np.arange(n),
                         {sid: (scene.image, scene.walkable, scene.semantic)}, f.grid)
    return gd, mpp


def legacy_predict(f, history, scene) -> Prediction:
    """The pre-issue-15 ``P2TForecaster.predict`` of forecaster ``f`` (same weights and options)."""
    h = np.asarray(history, dtype=float)
    n = len(h)
    traj = np.zeros((n, f.k, HORIZON_STEPS, 2))
    prob = np.full((n, f.k), 1.0 / f.k)
    ok = np.isfinite(h).all(-1).sum(1) >= 2
    if (~ok).any():
        fb = f._fallback.predict(h[~ok], None)
        traj[~ok], prob[~ok] = fb.trajectories, fb.probabilities
    if not ok.any():
        return Prediction(traj, prob)
    gen = torch.Generator().manual_seed(f.seed)
    hm = h[ok]
    gd, mpp = legacy_grid_data(f, hm, scene)
    cell_px = gd.cell_px
    v = fit_velocity(hm, 4) / mpp
    rot = rotation(gd.heading)
    v_local = np.einsum("nji,nj->ni", rot, v) / cell_px[:, None] * FORECAST_DT_S
    cand = sample_candidates(f, gd, v_local, gen)
    c, p, _ = kmeans(cand.flatten(2).double(), torch.ones(cand.shape[:2], dtype=torch.float64), f.k, f.kmeans_iters)
    modes = c.view(len(hm), f.k, HORIZON_STEPS, 2).numpy() * cell_px[:, None, None, None]
    world_px = local_to_world(modes, gd.origin_px, gd.heading)
    traj[ok] = world_px * mpp
    prob[ok] = p.numpy()
    return Prediction(traj, prob)
