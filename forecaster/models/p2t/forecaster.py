"""The ``p2t`` forecaster: goal heatmap -> IRL reward -> grid plans -> attention-GRU generator -> k-means to K.

Per agent: ``goals`` goals are sampled from the goal model, the goal-conditioned MDP is solved on
the learned reward and ``rollouts`` grid paths are drawn in all (``rollouts / goals`` per goal).
Each path is decoded by the generator with its own noise z (so one plan yields several speeds),
and the ``rollouts`` decoded trajectories are clustered to K modes by weighted k-means
(farthest-point initialisation, deterministic); a mode's probability is its cluster's share of
the roll-outs. More roll-outs cover the distribution better and cost time linearly (the decoder
dominates); see forecaster/weights/MODEL_CARD_generator.md.

Works on any scene: crops are cut from the :class:`~forecaster.api.SceneContext` (image,
walkable, semantic, meters_per_pixel). Without a scene (``None``, e.g. the synthetic plaza) the
crops are neutral (uniform grey, all walkable, no labels, inside the image). Agents with fewer
than 2 observed points fall back to ``cv-noise`` (which spreads K samples around a standstill).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from forecaster.api import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS, Prediction, SceneContext
from forecaster.checkpoint import load_checked
from forecaster.models.baselines import ConstantVelocityNoise, fit_velocity
from forecaster.models.p2t.dataset import CHANNELS, MAX_PATH, GridData, agent_frames, build_grid_data
from forecaster.models.p2t.generator import GeneratorConfig, TrajectoryGenerator, waypoints_from_paths
from forecaster.models.p2t.grid import local_to_world, rotation, world_to_local
from forecaster.models.p2t.kmeans import kmeans
from forecaster.models.p2t.plans import PlannerModels
from forecaster.models.p2t.train import WEIGHTS_DIR

DEFAULT_WEIGHTS = WEIGHTS_DIR / "p2t_generator.pt"
NEUTRAL_METERS_PER_PIXEL = 0.037  # typical SDD scale, used only when no scene is given
NEUTRAL_GREY = 128


def load_generator(path: str | Path = DEFAULT_WEIGHTS) -> tuple[TrajectoryGenerator, PlannerModels, dict]:
    """(generator in eval mode, the planner it was trained with, checkpoint dict)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"p2t: generator weights {path} not found (train them with `forecaster train p2t-generator`)")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    if ck.get("kind") != "generator":
        raise ValueError(f"p2t: {path} is not a generator checkpoint (kind={ck.get('kind')!r})")
    model = TrajectoryGenerator(GeneratorConfig(**ck["config"]))
    load_checked(model, ck["state_dict"], path)
    planner = PlannerModels.from_snapshot(ck["planner"], str(path))
    if planner.grid.as_dict() != ck["grid"]:
        raise ValueError(f"p2t: {path}: generator trained on grid {ck['grid']}, planner snapshot has {planner.grid.as_dict()}")
    return model.eval(), planner, ck


def neutral_grid_data(history_px: np.ndarray, meters_per_pixel: float, grid) -> GridData:
    """GridData of agents without a scene: every crop is uniform grey, all walkable, no labels, inside."""
    n = len(history_px)
    h, origin, heading = agent_frames(history_px)
    cell = grid.cell_size_px(np.full(n, meters_per_pixel))
    hist = world_to_local(h, origin, heading) / cell[:, None, None]
    crops = np.zeros((n, len(CHANNELS), grid.crop_size, grid.crop_size), np.uint8)
    crops[:, :3] = NEUTRAL_GREY
    crops[:, CHANNELS.index("walkable")] = 255
    crops[:, CHANNELS.index("inside")] = 255
    return GridData(crops, hist.astype(np.float32), np.zeros((n, HORIZON_STEPS, 2), np.float32), origin, heading, cell,
                    np.full(n, meters_per_pixel), np.full(n, -1, np.int64), np.full((n, MAX_PATH), -1, np.int64),
                    np.zeros(n, bool), np.array(["none"] * n), np.arange(n, dtype=np.int64))


class P2TForecaster:
    """Registered as ``p2t`` (lazily, in forecaster/models/__init__.py).

    Attributes: k (modes), seed, rollouts (decoded roll-outs per agent, clustered to k), goals
    (sampled goals per agent; rollouts/goals roll-outs each), kmeans_iters, noise_scale (std of z),
    weights (generator checkpoint; default forecaster/weights/p2t_generator.pt), chunk (agents per
    decoding batch)."""

    name = "p2t"
    needs_scene = True

    def __init__(self, k: int = 20, seed: int = 0, rollouts: int = 200, goals: int = 20, kmeans_iters: int = 5,
                 noise_scale: float = 1.0, weights: str | Path | None = None, chunk: int = 64):
        if k < 1 or rollouts < k or goals < 1:
            raise ValueError(f"p2t: need k >= 1, rollouts >= k and goals >= 1 (got k={k}, rollouts={rollouts}, goals={goals})")
        self.k, self.seed, self.rollouts, self.goals = k, seed, rollouts, min(goals, rollouts)
        self.kmeans_iters, self.noise_scale, self.chunk = kmeans_iters, noise_scale, chunk
        self.checkpoint_path = str(Path(weights) if weights else DEFAULT_WEIGHTS)
        self.generator, self.planner, self._ckpt = load_generator(self.checkpoint_path)
        self.grid = self.planner.grid
        self._fallback = ConstantVelocityNoise(k=k, seed=seed)
        # what determines the output besides the weights (testbed result caching hashes it)
        self.params = {"k": k, "seed": seed, "rollouts": rollouts, "goals": self.goals, "kmeans_iters": kmeans_iters,
                       "noise_scale": noise_scale}

    # -- scene + history -> grid data -------------------------------------------------------------
    def grid_data(self, history_m: np.ndarray, scene: SceneContext | None) -> tuple[GridData, float]:
        """(GridData, metres per pixel) for histories [N, 8, 2] m; crops cut from the scene context."""
        mpp = float(scene.meters_per_pixel) if scene is not None else NEUTRAL_METERS_PER_PIXEL
        hist_px = history_m / mpp
        n = len(hist_px)
        if scene is None or scene.image is None:
            return neutral_grid_data(hist_px, mpp, self.grid), mpp
        sid = scene.scene_id
        gd = build_grid_data(hist_px, None, np.full(n, mpp), np.array([sid] * n), np.arange(n),
                             {sid: (scene.image, scene.walkable, scene.semantic)}, self.grid)
        return gd, mpp

    # -- the model --------------------------------------------------------------------------------
    @torch.no_grad()
    def sample_candidates(self, gd: GridData, cv_cells: np.ndarray, gen: torch.Generator) -> torch.Tensor:
        """Decoded roll-outs [N, rollouts, 12, 2] (cells, agent frame)."""
        per_goal = -(-self.rollouts // self.goals)
        m = self.rollouts
        out = []
        size = self.grid.size
        for s in range(0, len(gd), self.chunk):
            sub = gd.select(np.arange(s, min(s + self.chunk, len(gd))))
            plans = self.planner.plan(sub, self.goals, per_goal, gen, chunk=self.chunk)
            paths = plans.paths[:, :m]
            b = len(sub)
            agent = torch.arange(b).repeat_interleave(m)
            xy, f, mask = waypoints_from_paths(paths.reshape(b * m, -1), plans.feats, agent, size)
            z = torch.randn((b * m, self.generator.cfg.noise), generator=gen) * self.noise_scale
            traj, _ = self.generator(torch.from_numpy(sub.hist), torch.from_numpy(cv_cells[s:s + b]).float(), agent,
                                     xy, f, mask, z)
            out.append(traj.view(b, m, HORIZON_STEPS, 2))
        return torch.cat(out) if out else torch.zeros((0, m, HORIZON_STEPS, 2))

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        h = np.asarray(history, dtype=float)
        if h.ndim != 3 or h.shape[1:] != (HISTORY_STEPS, 2):
            raise ValueError(f"history must be [N, {HISTORY_STEPS}, 2] metres, got shape {h.shape}")
        n = len(h)
        traj = np.zeros((n, self.k, HORIZON_STEPS, 2))
        prob = np.full((n, self.k), 1.0 / self.k)
        ok = np.isfinite(h).all(-1).sum(1) >= 2
        if (~ok).any():
            fb = self._fallback.predict(h[~ok], None)
            traj[~ok], prob[~ok] = fb.trajectories, fb.probabilities
        if not ok.any():
            return Prediction(traj, prob)
        gen = torch.Generator().manual_seed(self.seed)
        hm = h[ok]
        gd, mpp = self.grid_data(hm, scene)
        cell_px = gd.cell_px
        # CV velocity from the NaN-padded history (world, m/s) -> agent frame, cells per step
        v = fit_velocity(hm, 4) / mpp
        rot = rotation(gd.heading)
        v_local = np.einsum("nji,nj->ni", rot, v) / cell_px[:, None] * FORECAST_DT_S
        cand = self.sample_candidates(gd, v_local, gen)
        c, p, _ = kmeans(cand.flatten(2).double(), torch.ones(cand.shape[:2], dtype=torch.float64), self.k, self.kmeans_iters)
        modes = c.view(len(hm), self.k, HORIZON_STEPS, 2).numpy() * cell_px[:, None, None, None]
        world_px = local_to_world(modes, gd.origin_px, gd.heading)
        traj[ok] = world_px * mpp
        prob[ok] = p.numpy()
        return Prediction(traj, prob)
