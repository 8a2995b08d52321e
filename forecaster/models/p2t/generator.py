"""Trajectory generator (the seed paper's part 2): plans (grid cell paths) -> continuous trajectories.

* Past encoder: a GRU over the history (agent frame, cell units; positions and velocities).
* Way-point encoder: the planned path's cells as way-points, a bidirectional GRU over
  (cell-centre coordinates, normalised index, scene features at the cell).
* Decoder: a GRU cell run for 12 steps of 0.4 s with soft (Bahdanau, additive) attention over
  the way-point encodings; the attention score also sees the way-point's offset from the current
  decoded position (location-aware), so the decoder can attend to the way-points ahead of it.
  It outputs a residual over the constant-velocity extrapolation (zero-initialised output layer:
  an untrained generator is exactly CV). A noise vector ``z`` enters the initial state and every
  step, so one plan can be decoded into several speeds (used by the best-of-K fine-tuning).

Everything is in the agent frame (origin at the newest observed point, +x along the heading,
units of grid cells), as produced by :mod:`forecaster.models.p2t.dataset`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from forecaster.data.annotations import LABELS
from forecaster.models.baselines import fit_velocity
from forecaster.models.p2t.encoders import YNET_LABELS
from forecaster.models.p2t.grid import cell_centres_local

CELL_FEATURES = ("b", "g", "r", "walkable", *(f"ynet{k}" for k in range(1, YNET_LABELS + 1)), "inside", "reward", "goal_logp")
MAX_WAYPOINTS = 24  # way-points kept per plan (a pedestrian covers far fewer cells in 4.8 s)
AGENT_CLASSES = LABELS  # the SDD classes, Pedestrian first (index 0: also the class of TrajNet and of unknown agents)


def class_index(classes) -> np.ndarray:
    """int64 [N] indices into ``AGENT_CLASSES`` of class names [N] (case-insensitive); a name that is
    not an SDD class raises, naming it and the known ones."""
    lookup = {c.lower(): i for i, c in enumerate(AGENT_CLASSES)}
    names = [str(c).lower() for c in np.asarray(classes).ravel()]
    bad = sorted({n for n in names if n not in lookup})
    if bad:
        raise ValueError(f"p2t: unknown agent class(es) {bad}; expected one of {list(AGENT_CLASSES)}")
    return np.array([lookup[n] for n in names], dtype=np.int64)


@dataclass(frozen=True)
class GeneratorConfig:
    """Attributes: hidden (past encoder and decoder GRU size), wp_hidden (way-point bi-GRU size per
    direction), attn (attention width), noise (dimension of z), features (per-cell scene features),
    horizon (decoded steps), classes (0: no class input; else the agent class, an index into
    ``AGENT_CLASSES``, enters as a learned embedding added to the history encoding)."""

    hidden: int = 64
    wp_hidden: int = 32
    attn: int = 32
    noise: int = 8
    features: int = len(CELL_FEATURES)
    horizon: int = HORIZON_STEPS
    classes: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def cell_feature_maps(crops: torch.Tensor, reward: torch.Tensor, goal_logp: torch.Tensor, crop_per_cell: int) -> torch.Tensor:
    """float [B, F, size, size] scene features per grid cell (see ``CELL_FEATURES``).

    ``crops``: uint8 [B, 6, S, S] heading-aligned crops; ``reward``: [B, size, size] learned path
    reward (<= 0); ``goal_logp``: [B, size*size] goal-model log-probabilities.
    """
    x = crops.float()
    inside = x[:, 5:6] / 255.0
    rgb = (x[:, :3] / 255.0 - 0.45) / 0.25 * inside
    walk = x[:, 3:4] / 255.0
    lab = crops[:, 4].long()
    onehot = torch.stack([(lab == k).float() for k in range(1, YNET_LABELS + 1)], dim=1)
    pooled = F.avg_pool2d(torch.cat((rgb, walk, onehot, inside), 1), crop_per_cell)
    b, size = reward.shape[0], reward.shape[-1]
    logp = (goal_logp.view(b, 1, size, size) + np.log(size * size)) / 5.0
    return torch.cat((pooled, reward[:, None].float(), logp.float()), 1)


def cv_velocity_cells(hist_cells: np.ndarray) -> np.ndarray:
    """Constant velocity [N, 2] in cells per forecast step (newest 4 points) of agent-frame histories."""
    return fit_velocity(np.asarray(hist_cells, float), fit_steps=4) * FORECAST_DT_S


def waypoints_from_paths(paths: torch.Tensor, feats: torch.Tensor, agent: torch.Tensor, size: int,
                         max_len: int = MAX_WAYPOINTS) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Way-point inputs of flat-cell paths [P, L] (-1 padded, first cell = the centre) of agents ``agent`` [P].

    Returns (xy [P, L', 2] cell-centre coordinates in cells, features [P, L', F] gathered from
    ``feats`` [A, F, size, size], mask [P, L'] bool), L' = min(max path length, max_len).
    """
    lengths = (paths >= 0).sum(1).clamp(min=1, max=max_len)
    lmax = int(lengths.max()) if len(paths) else 1
    p = paths[:, :lmax]
    mask = torch.arange(lmax)[None] < lengths[:, None]
    cells = torch.where(mask & (p >= 0), p, torch.full_like(p, (size * size) // 2))
    centres = torch.as_tensor(cell_centres_local(size), dtype=torch.float32)
    xy = centres[cells]
    fmap = feats.flatten(2)  # [A, F, size*size]
    f = fmap[agent[:, None], :, cells]  # [P, L', F]
    return xy, f.float(), mask


class TrajectoryGenerator(nn.Module):
    """Plans + histories -> K continuous trajectories, with attention weights over way-points."""

    def __init__(self, cfg: GeneratorConfig = GeneratorConfig()):
        super().__init__()
        self.cfg = cfg
        h, w, a = cfg.hidden, cfg.wp_hidden, cfg.attn
        self.hist_gru = nn.GRU(4, h, batch_first=True)
        if cfg.classes:  # zero-initialised: a class-free generator loaded into it predicts exactly as before
            self.class_emb = nn.Embedding(cfg.classes, h)
            nn.init.zeros_(self.class_emb.weight)
        self.wp_in = nn.Sequential(nn.Linear(3 + cfg.features, w), nn.ReLU())
        self.wp_gru = nn.GRU(w, w, batch_first=True, bidirectional=True)
        self.init = nn.Sequential(nn.Linear(h + 2 * w + cfg.noise + 2, h), nn.Tanh())
        self.att_h = nn.Linear(h, a)
        self.att_e = nn.Linear(2 * w, a, bias=False)
        self.att_rel = nn.Linear(2, a, bias=False)
        self.att_v = nn.Linear(a, 1, bias=False)
        self.dec = nn.GRUCell(2 + 2 + 2 * w + cfg.noise, h)
        self.out = nn.Linear(h + 2 * w, 2)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def encode_history(self, hist: torch.Tensor, cls: torch.Tensor | None = None) -> torch.Tensor:
        """[A, 8, 2] cells (+ class indices [A], used when the generator has a class input; None:
        Pedestrian) -> [A, hidden]."""
        vel = torch.diff(hist, dim=1, prepend=hist[:, :1])
        _, h = self.hist_gru(torch.cat((hist, vel), -1))
        if not self.cfg.classes:
            return h[-1]
        if cls is None:
            cls = torch.zeros(len(hist), dtype=torch.long)
        return h[-1] + self.class_emb(cls)

    def encode_waypoints(self, xy: torch.Tensor, feats: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(encodings [P, L, 2w], summary [P, 2w]) of way-points xy [P, L, 2], features [P, L, F], mask [P, L]."""
        lengths = mask.sum(1)
        idx = torch.arange(xy.shape[1], dtype=xy.dtype)[None].expand(xy.shape[0], -1) / lengths[:, None].clamp(min=1)
        x = self.wp_in(torch.cat((xy, idx[..., None], feats), -1))
        packed = nn.utils.rnn.pack_padded_sequence(x, lengths.cpu(), batch_first=True, enforce_sorted=False)
        out, h = self.wp_gru(packed)
        enc, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=xy.shape[1])
        return enc, torch.cat((h[0], h[1]), -1)

    def decode(self, h_hist: torch.Tensor, cv: torch.Tensor, wp_xy: torch.Tensor, enc: torch.Tensor,
               summary: torch.Tensor, mask: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Trajectories [P, T, 2] (cells, agent frame) and attention weights [P, T, L].

        ``h_hist`` [P, hidden], ``cv`` [P, 2] CV velocity (cells per step), ``wp_xy`` [P, L, 2],
        ``enc`` [P, L, 2w], ``summary`` [P, 2w], ``mask`` [P, L], ``z`` [P, noise].
        """
        h = self.init(torch.cat((h_hist, summary, z, cv), -1))
        # additive score v^T tanh(W_h h + W_e enc_j + W_r (wp_j - cur)); W_r is linear, so W_r wp_j is precomputed
        keys = self.att_e(enc) + self.att_rel(wp_xy)
        neg = torch.finfo(keys.dtype).min
        cur = torch.zeros_like(cv)
        res = torch.zeros_like(cv)
        traj, attn = [], []
        for t in range(self.cfg.horizon):
            e = self.att_v(torch.tanh((self.att_h(h) - self.att_rel(cur))[:, None] + keys))[..., 0]
            alpha = torch.softmax(e.masked_fill(~mask, neg), dim=1)
            ctx = (alpha[..., None] * enc).sum(1)
            h = self.dec(torch.cat((cur, cv, ctx, z), -1), h)
            res = res + self.out(torch.cat((h, ctx), -1))
            cur = cv * (t + 1) + res
            traj.append(cur)
            attn.append(alpha)
        return torch.stack(traj, 1), torch.stack(attn, 1)

    def forward(self, hist: torch.Tensor, cv: torch.Tensor, agent: torch.Tensor, wp_xy: torch.Tensor,
                wp_feats: torch.Tensor, mask: torch.Tensor, z: torch.Tensor,
                cls: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Decode P plans of A agents: ``hist`` [A, 8, 2], ``cv`` [A, 2], ``agent`` [P] (row of each plan),
        ``cls`` [A] class indices (None: Pedestrian)."""
        h_hist = self.encode_history(hist, cls)
        enc, summary = self.encode_waypoints(wp_xy, wp_feats, mask)
        return self.decode(h_hist[agent], cv[agent], wp_xy, enc, summary, mask, z)
