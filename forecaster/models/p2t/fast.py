"""The ``p2t`` inference fast path (issue 15): the same model and the same random draws as the
frozen pre-speed-up path in :mod:`forecaster.models.p2t.legacy`, computed with less work.

What changed against the legacy path, and why the output does not (see the tests in
tests/forecaster/test_p2t_fast.py):

* Scene rasters (the scene image, walkable mask and labels downscaled to crop resolution) are
  cached per scene context instead of being resized on every call (:class:`RasterCache`).
* Both scene FCNs (goal: ``both`` features, reward: ``seg``) run on one shared network input in
  channels-last layout (oneDNN's fast path: ~3x on the 100 x 100 crops, max-pooling ~7x); the
  per-cell features of the generator reuse the same input. Without a scene every crop is the same
  neutral crop, so the scene branches run once and are broadcast.
* Soft value iteration runs once per distinct (agent, goal), as before, optionally with the
  per-row early stop of :func:`~forecaster.models.p2t.mdp.soft_value_iteration` (``vi_tol``).
  Roll-outs read a [distinct rows x cells x 5] probability table instead of copying the policy
  per sampled goal, and stop doing work once every path has ended (the random draws of the
  remaining steps are still made, so the noise z that follows is the same).
* Way-points are encoded once per distinct (agent, path): most of the 200 roll-outs of an agent
  repeat a few paths (on coupa_0, 310 distinct of 4000).
* The decoder is the same GRU cell and attention, rearranged: the constant parts of the GRU input
  (CV velocity, z) are projected once; attention context enters the GRU and output layers through
  per-way-point projections precomputed on the distinct paths (``sum_j alpha_j (W enc_j)`` instead
  of ``W sum_j alpha_j enc_j``); h is projected for the GRU, the next attention query and the
  output in one matrix product; and roll-outs are grouped by path length, so attention runs over
  each group's own longest path (paths of one cell, the standing agents, need none: alpha = 1).
* Everything runs under ``torch.inference_mode``; there is no Python loop over agents.

Floating-point sums are associated differently, so trajectories agree with the legacy path to
~1e-5 cells, not bit for bit.
"""

from __future__ import annotations

import copy
from collections import OrderedDict

import numpy as np
import torch
import torch.nn.functional as F

from forecaster.constants import HORIZON_STEPS
from forecaster.models.p2t.dataset import SceneRasters, scene_rasters
from forecaster.models.p2t.encoders import YNET_LABELS
from forecaster.models.p2t.generator import MAX_WAYPOINTS, TrajectoryGenerator, waypoints_from_paths
from forecaster.models.p2t.goal import cv_heatmap, sample_goals
from forecaster.models.p2t.mdp import END, N_ACTIONS, log_partition_from, soft_value_iteration
from forecaster.models.p2t.plans import PlannerModels

LENGTH_GROUPS = (1, 4, 8, 16, MAX_WAYPOINTS)
# ablations (forecaster ablate p2t): the uniform reward fitted on val (MODEL_CARD: best of 12 values for the
# expert-path likelihood) and the CV goal heatmap's width fitted on val for best-of-20 (0.9 cells)
CONSTANT_REWARD = -3.5
CV_GOAL_SIGMA_CELLS = 0.9
ABLATIONS = ("none", "constant_reward", "cv_goals", "no_plans")  # roll-outs are decoded in groups of paths up to these lengths


class RasterCache:
    """Scene rasters at crop resolution, per (scene id, image object, cell size); a few scenes kept.

    Keyed by the identity of the arrays in the :class:`SceneContext` (a context is immutable and
    the closed loop passes the same one every step); a new image array gives a new entry."""

    def __init__(self, size: int = 4):
        self.size = size
        self._d: OrderedDict = OrderedDict()

    def get(self, scene, px_per_crop: float) -> SceneRasters:
        arrays = (scene.image, scene.walkable, scene.semantic)
        key = (scene.scene_id, *map(id, arrays), scene.image.shape, px_per_crop)
        hit = self._d.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], arrays)):  # the same objects, not reused ids
            self._d.move_to_end(key)
            return hit[1]
        r = scene_rasters(scene.image, scene.walkable, scene.semantic, px_per_crop)
        self._d[key] = (arrays, r)
        while len(self._d) > self.size:
            self._d.popitem(last=False)
        return r


def scene_input_both(crops: torch.Tensor) -> torch.Tensor:
    """``scene_input(crops, "both")`` (rgb, walkable, Y-Net one-hot, inside), channels-last float32."""
    c = crops.permute(0, 2, 3, 1)  # [B, S, S, 6] uint8 view
    x = c.float()
    inside = x[..., 5:6] / 255.0
    rgb = (x[..., :3] / 255.0 - 0.45) / 0.25 * inside
    walk = x[..., 3:4] / 255.0
    onehot = (c[..., 4:5] == torch.arange(1, YNET_LABELS + 1, dtype=torch.uint8)).float()
    return torch.cat((rgb, walk, onehot, inside), -1).permute(0, 3, 1, 2)  # NCHW view of NHWC memory


class FastPlanner:
    """Inference copies of the goal and reward models (channels-last scene FCNs) + batched planning."""

    def __init__(self, planner: PlannerModels):
        self.planner, self.grid = planner, planner.grid
        self.goal, self.reward = planner.goal_model, planner.reward_model
        for m in (self.goal, self.reward):
            if m.features not in ("both", "seg"):
                raise ValueError(f"p2t fast path: scene features {m.features!r} not supported")
        self.goal_fcn, self.reward_fcn = _both_input_fcn(self.goal), _both_input_fcn(self.reward)

    def _fcn(self, fcn, x: torch.Tensor) -> torch.Tensor:
        return fcn(x.contiguous(memory_format=torch.channels_last))[:, 0]

    def features(self, crops: torch.Tensor, hist: torch.Tensor, uniform: bool,
                 ablation: str = "none", reach_weight: float = 0.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(cell features [B, F, s, s], goal log-probabilities [B, s*s], reward [B, s, s]); ``uniform``:
        all crops are the same (no scene), so the scene branches run on the first only. ``ablation``
        (``forecaster ablate p2t``): ``constant_reward`` replaces the learned reward by CONSTANT_REWARD
        (planning and the generator's reward feature), ``cv_goals`` the goal heatmap by the CV one."""
        b = len(crops)
        x = scene_input_both(crops[:1] if uniform else crops)
        sg, sr = self._fcn(self.goal_fcn, x), self._fcn(self.reward_fcn, x)
        pooled = F.avg_pool2d(x, self.grid.crop_per_cell).contiguous()
        if uniform:
            sg, sr, pooled = sg.expand(b, -1, -1), sr.expand(b, -1, -1), pooled.expand(b, -1, -1, -1)
        logp = torch.log_softmax((sg + self.goal.motion(hist)).flatten(1), dim=1)
        reward = self.reward.combine(sr, hist)
        if ablation == "constant_reward":
            reward = torch.full_like(reward, CONSTANT_REWARD)
        elif ablation == "cv_goals":
            logp = torch.from_numpy(cv_heatmap(hist.numpy().astype(float), self.grid, CV_GOAL_SIGMA_CELLS)).float()
        if reach_weight:  # goals weighted by how much more reachable the reward makes them than a uniform one
            start = self.grid.centre_index
            gain = log_partition_from(reward, start) - log_partition_from(torch.full_like(reward, CONSTANT_REWARD), start)
            logp = torch.log_softmax(logp + reach_weight * gain, dim=1)
        size = self.grid.size
        lp = (logp.view(b, 1, size, size) + np.log(size * size)) / 5.0
        return torch.cat((pooled, reward[:, None].float(), lp.float()), 1), logp, reward

    def plan(self, crops: torch.Tensor, hist: torch.Tensor, uniform: bool, goals: int, per_goal: int,
             gen: torch.Generator, vi_tol: float | None, max_len: int = MAX_WAYPOINTS,
             ablation: str = "none", reach_weight: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
        """(cell features [B, F, s, s], paths [B, goals * per_goal, max_len]); same random draws as legacy.
        ``ablation``: see :meth:`features`; ``no_plans`` replaces every path by the start cell alone."""
        b, size = len(crops), self.grid.size
        cells = size * size
        feats, logp, reward = self.features(crops, hist, uniform, ablation, reach_weight)
        g = sample_goals(logp, goals, gen)
        pair = (torch.arange(b)[:, None] * cells + g).reshape(-1)
        uniq, inv = torch.unique(pair, return_inverse=True)
        pol = soft_value_iteration(reward[uniq // cells], uniq % cells, tol=vi_tol)
        table = pol.log_pi.exp().flatten(2).transpose(1, 2).reshape(-1, N_ACTIONS)  # [U * cells, 5]
        paths = rollout_table(table, inv, cells, size, self.grid.centre_index, per_goal, max_len, gen)
        if ablation == "no_plans":
            paths = torch.full_like(paths, -1)
            paths[..., 0] = self.grid.centre_index
        return feats, paths.view(b, goals * per_goal, max_len)


def _both_input_fcn(model) -> torch.nn.Sequential:
    """Channels-last inference copy of a model's scene FCN that reads the ``both`` input: a ``seg`` model
    gets zero first-layer weights on the three rgb channels (so no sliced copy of the input is made)."""
    net = copy.deepcopy(model.scene.net).eval()
    if model.features == "seg":
        old = net[0]
        conv = torch.nn.Conv2d(old.in_channels + 3, old.out_channels, old.kernel_size, old.stride, old.padding,
                               old.dilation, padding_mode=old.padding_mode)
        with torch.no_grad():
            conv.weight.zero_()
            conv.weight[:, 3:] = old.weight
            conv.bias.copy_(old.bias)
        net[0] = conv
    return net.to(memory_format=torch.channels_last)


def rollout_table(table: torch.Tensor, inv: torch.Tensor, cells: int, size: int, start: int, samples: int,
                  max_len: int, gen: torch.Generator) -> torch.Tensor:
    """Roll-outs [R, samples, max_len] of rows ``inv`` [R] of a policy table [U * cells, 5]; the same
    draws as :func:`~forecaster.models.p2t.mdp.rollout` on the per-row policies."""
    n = len(inv) * samples
    base = inv.repeat_interleave(samples) * cells
    cur = torch.full((n,), start, dtype=torch.long)
    alive = torch.ones(n, dtype=torch.bool)
    out = torch.full((n, max_len), -1, dtype=torch.long)
    step = torch.tensor([-size, size, -1, 1, 0])
    dummy = None
    for t in range(max_len):
        if dummy is not None:  # every path has ended: only keep the random stream in step
            dummy.exponential_(generator=gen)  # what multinomial(probs [n, 5], 1) draws (tested)
            continue
        out[:, t] = torch.where(alive, cur, -1)
        probs = table.index_select(0, base + cur)
        a = torch.multinomial(probs, 1, generator=gen)[:, 0]
        alive &= a != END
        cur = torch.where(alive, cur + step[a], cur)
        if not bool(alive.any()):
            dummy = torch.empty((n, N_ACTIONS))
    return out.view(len(inv), samples, max_len)


class FastDecoder:
    """:meth:`TrajectoryGenerator.forward` for many roll-outs that share few distinct paths (inference only)."""

    def __init__(self, gen: TrajectoryGenerator, block: int = 1024):
        self.g, self.block = gen, block
        c = gen.cfg
        self.h, self.w2, self.a = c.hidden, 2 * c.wp_hidden, c.attn
        wih = gen.dec.weight_ih.detach()  # [3h, 2 + 2 + 2w + noise]: cur, cv, ctx, z
        self.w_cur, self.w_cv = wih[:, 0:2].T.contiguous(), wih[:, 2:4]
        self.w_ctx, self.w_z = wih[:, 4:4 + self.w2], wih[:, 4 + self.w2:]
        self.b_ih = gen.dec.bias_ih.detach()
        wo = gen.out.weight.detach()  # [2, h + 2w]
        # per way-point projections of enc: GRU input (3h) and output layer (2)
        self.w_enc = torch.cat((self.w_ctx, wo[:, self.h:]), 0).T.contiguous()  # [2w, 3h + 2]
        # h -> (GRU hidden gates 3h, attention query a, output 2)
        self.w_h = torch.cat((gen.dec.weight_hh.detach(), gen.att_h.weight.detach(), wo[:, :self.h]), 0).T.contiguous()
        self.b_h = torch.cat((gen.dec.bias_hh.detach(), gen.att_h.bias.detach(), gen.out.bias.detach()))
        self.w_rel = gen.att_rel.weight.detach().T.contiguous()  # [2, a]
        self.v = gen.att_v.weight.detach()[0]  # [a]

    def _steps(self, h: torch.Tensor, gi_const: torch.Tensor, cv_r: torch.Tensor, out_const: torch.Tensor,
               att: list, b_hn: torch.Tensor) -> torch.Tensor:
        """The 12 decoder steps of one row block: trajectories [R, T, 2]."""
        H, A = self.h, self.a
        p = len(h)
        w_c0, w_c1 = self.w_cur[0], self.w_cur[1]
        hb = torch.mm(h, self.w_h)
        cur = torch.zeros((p, 2))
        res = torch.zeros((p, 2))
        out = torch.empty((p, self.g.cfg.horizon, 2))
        neg = torch.finfo(torch.float32).min
        H2, H3 = 2 * H, 3 * H
        for t in range(self.g.cfg.horizon):
            gi = torch.addcmul(gi_const, cur[:, :1], w_c0).addcmul_(cur[:, 1:], w_c1)  # [P, 3h]
            ctx_out = out_const
            if att:
                q = torch.addmm(hb[:, H3:H3 + A], cur, self.w_rel, alpha=-1.0)  # att_h(h) - att_rel(cur), bias in keys
                ctx_out = out_const.clone()
                for lo, hi, k, m, pr, _ in att:
                    e = torch.tanh(q[lo:hi, None] + k) @ self.v  # [n, L]
                    alpha = torch.softmax(e.masked_fill_(~m, neg), dim=1)
                    c = torch.bmm(alpha[:, None], pr)[:, 0]
                    gi[lo:hi] += c[:, :H3]
                    ctx_out[lo:hi] += c[:, H3:]
            rz = torch.sigmoid(gi[:, :H2] + hb[:, :H2])
            n = torch.addcmul(gi[:, H2:], rz[:, :H], hb[:, H2:H3] + b_hn).tanh_()
            h = torch.lerp(n, h, rz[:, H:])  # (1 - z) n + z h
            hb = torch.mm(h, self.w_h)
            res += hb[:, H3 + A:]
            res += ctx_out
            cur = torch.addcmul(res, cv_r, torch.tensor(float(t + 1)))
            out[:, t] = cur
        return out

    def __call__(self, hist: torch.Tensor, cv: torch.Tensor, agent: torch.Tensor, uidx: torch.Tensor,
                 wp_xy: torch.Tensor, wp_f: torch.Tensor, mask: torch.Tensor, z: torch.Tensor,
                 cls: torch.Tensor | None = None) -> torch.Tensor:
        """Trajectories [P, T, 2] of P roll-outs: agent [P] (row of hist/cv/cls), uidx [P] (row of the distinct
        way-point inputs wp_xy [U, L, 2], wp_f [U, L, F], mask [U, L]); cls [A] class indices or None."""
        g, H, A = self.g, self.h, self.a
        p = len(agent)
        h_hist = g.encode_history(hist, cls)
        enc, summary = g.encode_waypoints(wp_xy, wp_f, mask)  # [U, L, 2w], [U, 2w]
        keys = g.att_e(enc) + g.att_rel(wp_xy)  # [U, L, a]
        proj = enc @ self.w_enc  # [U, L, 3h + 2]
        lengths = mask.sum(1)
        # group roll-outs by path length: attention over each group's longest path only
        plen = lengths[uidx]
        order = torch.argsort(plen, stable=True)
        agent, uidx, z, plen = agent[order], uidx[order], z[order], plen[order]
        cv_r = cv[agent]
        h = g.init(torch.cat((h_hist[agent], summary[uidx], z, cv_r), -1))
        gi_const = torch.addmm(self.b_ih, cv_r, self.w_cv.T) + z @ self.w_z.T  # [P, 3h]
        groups = []
        lo = 0
        bounds = torch.searchsorted(plen, torch.tensor(LENGTH_GROUPS), right=True).tolist()
        for lg, hi in zip(LENGTH_GROUPS, bounds):
            if hi > lo:
                u = uidx[lo:hi]
                if lg == 1:  # one way-point: alpha = 1, a constant context
                    gi_const[lo:hi] += proj[u, 0, :3 * H]
                    groups.append((lo, hi, None, None, None, proj[u, 0, 3 * H:]))
                else:
                    groups.append((lo, hi, keys[u, :lg], mask[u, :lg], proj[u, :lg], None))
            lo = max(lo, hi)
        att = [grp for grp in groups if grp[5] is None]
        # biases folded where they cost nothing per step: b_hh of the r, z gates into gi_const, the
        # attention-query bias into the keys, the output bias into the constant output context;
        # only b_hn (inside r * (W_hn h + b_hn)) is added to the hidden projection every step
        b_hh, b_att, b_out = self.b_h[:3 * H], self.b_h[3 * H:3 * H + A], self.b_h[3 * H + A:]
        gi_const[:, :2 * H] += b_hh[:2 * H]
        b_hn = b_hh[2 * H:]
        att = [(lo, hi, k + b_att, m, pr, c) for lo, hi, k, m, pr, c in att]
        out_const = b_out.expand(p, 2).clone()
        for lo, hi, _, _, _, const in groups:
            if const is not None:
                out_const[lo:hi] += const
        out = torch.empty((p, g.cfg.horizon, 2))
        # row blocks keep each step's working set (~3.6 kB per roll-out) in the L2 cache
        for s in range(0, p, self.block):
            e = min(s + self.block, p)
            blk = [(max(lo, s) - s, min(hi, e) - s, k[max(lo, s) - lo:min(hi, e) - lo], m[max(lo, s) - lo:min(hi, e) - lo],
                    pr[max(lo, s) - lo:min(hi, e) - lo], None) for lo, hi, k, m, pr, _ in att if lo < e and hi > s]
            out[s:e] = self._steps(h[s:e], gi_const[s:e], cv_r[s:e], out_const[s:e], blk, b_hn)
        traj = torch.empty_like(out)
        traj[order] = out
        return traj


def distinct_paths(paths: torch.Tensor, agent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(distinct paths [U, L], their agents [U], inverse [P]) of paths [P, L] of agents [P].

    Every path starts in the same cell and moves one cell per step, so (agent, length, moves) is a
    path's identity: 2 bits per move pack a path of up to 24 cells into one int64 with its length
    and agent, and a 1-d unique replaces the much slower row-wise one."""
    p, l = paths.shape
    if l > 24 or (len(agent) and int(agent.max()) >= 1 << 12):
        key = torch.cat((agent[:, None], paths), 1)
        uniq, inv = torch.unique(key, dim=0, return_inverse=True)
        return uniq[:, 1:], uniq[:, 0], inv
    n = (paths >= 0).sum(1)
    d = paths[:, 1:] - paths[:, :-1]
    step = torch.zeros_like(d)
    step[d == 1] = 1
    step[d < -1] = 2  # -size
    step[d > 1] = 3  # +size
    step = torch.where(paths[:, 1:] >= 0, step, torch.zeros_like(step))
    code = (step << (2 * torch.arange(l - 1))).sum(1)
    key = (agent << 51) | (n << 46) | code
    uniq, first, inv = _unique_first(key)
    return paths[first], agent[first], inv


def _unique_first(key: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(sorted distinct keys, index of one occurrence of each, inverse) of a 1-d tensor."""
    uniq, inv = torch.unique(key, return_inverse=True)
    first = torch.empty(len(uniq), dtype=torch.long)
    first.scatter_(0, inv, torch.arange(len(key)))
    return uniq, first, inv


def decode_plans(dec: FastDecoder, gd_hist: np.ndarray, cv_cells: np.ndarray, feats: torch.Tensor, paths: torch.Tensor,
                 size: int, z: torch.Tensor, cls: np.ndarray | None = None) -> torch.Tensor:
    """Decoded roll-outs [B, M, 12, 2] of paths [B, M, L] (cells, agent frame); ``cls`` [B] class indices or None."""
    b, m = paths.shape[:2]
    agent = torch.arange(b).repeat_interleave(m)
    up, ua, inv = distinct_paths(paths.reshape(b * m, -1), agent)
    xy, f, mask = waypoints_from_paths(up, feats, ua, size)
    c = None if cls is None else torch.from_numpy(np.asarray(cls, np.int64))
    traj = dec(torch.from_numpy(gd_hist), torch.from_numpy(cv_cells).float(), agent, inv, xy, f, mask, z, c)
    return traj.view(b, m, HORIZON_STEPS, 2)


__all__ = ["FastDecoder", "FastPlanner", "RasterCache", "decode_plans", "distinct_paths", "rollout_table"]
