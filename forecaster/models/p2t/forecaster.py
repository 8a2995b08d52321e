"""The ``p2t`` forecaster: goal heatmap -> IRL reward -> grid plans -> attention-GRU generator -> k-means to K.

Per agent: ``goals`` goals are sampled from the goal model, the goal-conditioned MDP is solved on
the learned reward and ``rollouts`` grid paths are drawn in all (``rollouts / goals`` per goal).
Each path is decoded by the generator with its own noise z (so one plan yields several speeds),
and the ``rollouts`` decoded trajectories are clustered to K modes by weighted k-means
(farthest-point initialisation, deterministic); a mode's probability is its cluster's share of
the roll-outs. More roll-outs cover the distribution better and cost time linearly (the decoder
dominates); see forecaster/weights/MODEL_CARD_generator.md.
Finally the least likely mode is replaced by the agent's constant-velocity extrapolation
(:meth:`P2TForecaster.with_cv_mode`): the generator learned pedestrians' speeds and undershoots
fast agents, and the smallest cluster is the cheapest mode to give up. For a still agent the next
``STILL_JITTER_MODES`` least likely modes become ``cv-noise`` samples
(:meth:`P2TForecaster.with_still_jitter`): a parked car or a standing pedestrian stays within its
box's wobble, where the generator's modes walk off.

Works on any scene: crops are cut from the :class:`~forecaster.api.SceneContext` (image,
walkable, semantic, meters_per_pixel). Without a scene (``None``, e.g. the synthetic plaza) the
crops are neutral (uniform grey, all walkable, no labels, inside the image). Agents with fewer
than 2 observed points fall back to ``cv-noise`` (which spreads K samples around a standstill).
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from forecaster.api import ClassAwareForecaster, Prediction, SceneContext
from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS
from forecaster.checkpoint import load_checked
from forecaster.digest import source_digest
from forecaster.models.baselines import ConstantVelocityNoise, extrapolate, fit_velocity
from forecaster.models.p2t.dataset import (
    CHANNELS, MAX_PATH, NEUTRAL_METERS_PER_PIXEL, GridData, agent_frames, extract_crops, neutral_grid_data,
)
from forecaster.models.p2t.fast import ABLATIONS, FastDecoder, FastPlanner, RasterCache, decode_plans
from forecaster.models.p2t.generator import GeneratorConfig, TrajectoryGenerator, class_index, waypoints_from_paths
from forecaster.models.p2t.grid import local_to_world, rotation, world_to_local
from forecaster.models.p2t.kmeans import kmeans
from forecaster.models.p2t.plans import PlannerModels
from forecaster.models.p2t.train import WEIGHTS_DIR

DEFAULT_WEIGHTS = WEIGHTS_DIR / "p2t_generator.pt"
# Speed-normalised planning grid for the classes TrajNet lacks (see P2TForecaster.cell_scales): the
# median speed of TrajNet train pedestrians over their 12 future steps (0.99 m/s, measured on train),
# and a cap on the cell multiplier (4: 6 m cells, +-75 m).
PEDESTRIAN_SPEED_MPS = 0.99
MAX_CELL_SCALE = 4.0
# An agent slower than this (CV velocity, m/s) is still; its modes get cv-noise samples.
CV_STILL_SPEED_MPS = 0.3
# Modes of a still agent given to cv-noise samples, among 0 / 3 / 6 / 10 on validation: TrajNet val minFDE
# 10.88 / 10.85 / 10.87 / 10.89 px, gates_8 parked cars 1.96 / 1.76 / 1.60 / 1.49 px (cv-noise 1.70); 6 is the
# fewest that beat cv-noise on every validation class (docs/p2t_classes/still_jitter_val.py, MODEL_CARD.md).
STILL_JITTER_MODES = 6
VI_TOL = 1e-3  # per-row early stop of soft value iteration (max |V_t - V_t-1|); see mdp.soft_value_iteration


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


class P2TForecaster(ClassAwareForecaster):
    """Registered as ``p2t`` (lazily, in forecaster/models/__init__.py).

    Agent classes (``predict(..., classes=...)``) set each non-pedestrian's planning grid
    (:meth:`cell_scales`) and, when the generator checkpoint has a class input
    (``GeneratorConfig.classes``), its class embedding; without ``classes`` every agent is a pedestrian.

    Attributes: k (modes), seed, rollouts (decoded roll-outs per agent, clustered to k), goals
    (sampled goals per agent; rollouts/goals roll-outs each), kmeans_iters, noise_scale (std of z),
    weights (generator checkpoint; default forecaster/weights/p2t_generator.pt), chunk (agents per
    planning/decoding batch; it also fixes the order of the random draws), num_threads (torch
    threads during ``predict``, restored afterwards; process-global, see :func:`torch_threads`;
    None leaves torch alone), vi_tol (early stop of soft value iteration, see
    :func:`~forecaster.models.p2t.mdp.soft_value_iteration`), legacy (run the frozen pre-issue-15
    implementation, :mod:`forecaster.models.p2t.legacy`, for benchmarks and tests), ablation and
    neutral_scene (``forecaster ablate p2t``: see :meth:`~forecaster.models.p2t.fast.FastPlanner.plan`;
    neutral_scene ignores the scene context and uses the neutral crop), use_classes (False: every
    agent is a pedestrian whatever the caller says; the class input's ablation, ``p2t-pedestrian``),
    reach_weight (goals re-weighted by the learned reward's reachability, ``FastPlanner.features``; 0, off,
    by default: it did not help on val, see MODEL_CARD.md), cv_mode (the constant-velocity extrapolation
    replaces the least likely mode, see :meth:`with_cv_mode`; on by default, off for ``p2t-no-cv``),
    still_jitter (modes of a still agent given to cv-noise samples, see :meth:`with_still_jitter`; 0:
    none; only with the CV mode, and at most k - 2)."""

    name = "p2t"
    needs_scene = True

    def __init__(self, k: int = 20, seed: int = 0, rollouts: int = 200, goals: int = 20, kmeans_iters: int = 5,
                 noise_scale: float = 1.0, weights: str | Path | None = None, chunk: int = 64,
                 num_threads: int | None = 1, vi_tol: float | None = VI_TOL, legacy: bool = False,
                 ablation: str = "none", neutral_scene: bool = False, use_classes: bool = True,
                 reach_weight: float = 0.0, cv_mode: bool = True, still_jitter: int = STILL_JITTER_MODES):
        if k < 1 or rollouts < k or goals < 1:
            raise ValueError(f"p2t: need k >= 1, rollouts >= k and goals >= 1 (got k={k}, rollouts={rollouts}, goals={goals})")
        if ablation not in ABLATIONS or (legacy and (ablation != "none" or neutral_scene)):
            raise ValueError(f"p2t: ablation must be one of {ABLATIONS} (not with legacy=True), got {ablation!r}")
        self.ablation, self.neutral_scene, self.use_classes = ablation, neutral_scene, use_classes
        self.reach_weight = float(reach_weight)
        self.cv_mode = bool(cv_mode) and k >= 2  # with one mode, CV would be all of the forecast
        if isinstance(still_jitter, bool) or not isinstance(still_jitter, int) or still_jitter < 0:
            raise ValueError(f"p2t: still_jitter must be an int >= 0 (modes given to cv-noise samples), got {still_jitter!r}")
        self.still_jitter = min(still_jitter, k - 2) if self.cv_mode else 0  # keep >= 1 generator mode
        if num_threads is not None and num_threads < 1:
            raise ValueError(f"p2t: num_threads must be >= 1 or None, got {num_threads}")
        self.k, self.seed, self.rollouts, self.goals = k, seed, rollouts, min(goals, rollouts)
        self.kmeans_iters, self.noise_scale, self.chunk = kmeans_iters, noise_scale, chunk
        self.num_threads, self.vi_tol, self.legacy = num_threads, vi_tol, legacy
        self.checkpoint_path = str(Path(weights) if weights else DEFAULT_WEIGHTS)
        self.generator, self.planner, self._ckpt = load_generator(self.checkpoint_path)
        self.grid = self.planner.grid
        self._fallback = ConstantVelocityNoise(k=k, seed=seed)
        self._fast_planner = FastPlanner(self.planner)
        self._decoder = FastDecoder(self.generator)
        self._rasters = RasterCache()
        # what determines the output besides the weights (testbed result caching hashes it)
        self.params = {"k": k, "seed": seed, "rollouts": rollouts, "goals": self.goals, "kmeans_iters": kmeans_iters,
                       "noise_scale": noise_scale, "vi_tol": vi_tol, **({"legacy": True} if legacy else {}),
                       **({"ablation": ablation} if ablation != "none" else {}),
                       **({"neutral_scene": True} if neutral_scene else {}),
                       **({} if use_classes else {"use_classes": False}),
                       **({"reach_weight": reach_weight} if reach_weight else {}),
                       **({} if self.cv_mode else {"cv_mode": False}),
                       **({"still_jitter": self.still_jitter} if self.cv_mode and self.still_jitter != STILL_JITTER_MODES else {})}

    def checkpoint_id(self) -> str:
        """Digest of the generator checkpoint (it embeds the goal/reward planner snapshot), the inference
        code and the sampling parameters: what this forecaster's output depends on."""
        from forecaster.models.p2t import fast

        return source_digest(type(self), self.checkpoint_path, fast.__file__, extra=repr(sorted(self.params.items())))

    # -- scene + history -> grid data -------------------------------------------------------------
    def grid_data(self, history_m: np.ndarray, scene: SceneContext | None,
                  cell_scale: np.ndarray | None = None) -> tuple[GridData, float]:
        """(GridData, metres per pixel) for histories [N, 8, 2] m; crops cut from the scene context;
        ``cell_scale`` [N] multiplies each agent's grid cell (None: 1)."""
        mpp = float(scene.meters_per_pixel) if scene is not None else NEUTRAL_METERS_PER_PIXEL
        hist_px = history_m / mpp
        n = len(hist_px)
        gd = neutral_grid_data(hist_px, mpp, self.grid, cell_scale)
        if scene is None or scene.image is None or not n:
            return gd, mpp
        # as build_grid_data, but the crops come from cached scene rasters (build_grid_data resizes the
        # whole scene image on every call); one raster scale per distinct cell size
        gd.scene_id = np.array([scene.scene_id] * n)
        for c in np.unique(gd.cell_px):
            rows = np.nonzero(gd.cell_px == c)[0]
            rasters = self._rasters.get(scene, float(c) / self.grid.crop_per_cell)
            gd.crops[rows] = extract_crops(rasters, gd.origin_px[rows], gd.heading[rows], self.grid.crop_size)
        return gd, mpp

    # -- the model --------------------------------------------------------------------------------
    @torch.inference_mode()
    def sample_candidates(self, gd: GridData, cv_cells: np.ndarray, gen: torch.Generator, uniform: bool = False,
                          cls: np.ndarray | None = None) -> torch.Tensor:
        """Decoded roll-outs [N, rollouts, 12, 2] (cells, agent frame); ``uniform``: all crops are the same;
        ``cls`` [N] class indices (None: pedestrians)."""
        per_goal = -(-self.rollouts // self.goals)
        m = self.rollouts
        out = []
        # chunks of agents, drawing random numbers in the same order as the legacy path (same output)
        for s in range(0, len(gd), self.chunk):
            e = min(s + self.chunk, len(gd))
            crops, hist = torch.from_numpy(gd.crops[s:e]), torch.from_numpy(gd.hist[s:e])
            feats, paths = self._fast_planner.plan(crops, hist, uniform, self.goals, per_goal, gen, self.vi_tol,
                                                   ablation=self.ablation, reach_weight=self.reach_weight)
            paths = paths[:, :m]
            z = torch.randn((len(crops) * m, self.generator.cfg.noise), generator=gen) * self.noise_scale
            out.append(decode_plans(self._decoder, gd.hist[s:e], cv_cells[s:e], feats, paths, self.grid.size, z,
                                    None if cls is None else cls[s:e]))
        return torch.cat(out) if out else torch.zeros((0, m, HORIZON_STEPS, 2))

    def predict(self, history: np.ndarray, scene: SceneContext | None, classes: np.ndarray | None = None) -> Prediction:
        h = np.asarray(history, dtype=float)
        if h.ndim != 3 or h.shape[1:] != (HISTORY_STEPS, 2):
            raise ValueError(f"history must be [N, {HISTORY_STEPS}, 2] metres, got shape {h.shape}")
        cls = None
        if classes is not None and self.use_classes:
            cls = class_index(classes)
            if cls.shape != (len(h),):
                raise ValueError(f"classes must be [N] = [{len(h)}] class names, got {len(cls)}")
        with torch_threads(self.num_threads):
            if self.legacy:
                from forecaster.models.p2t.legacy import legacy_predict

                return legacy_predict(self, h, scene)
            return self._predict(h, None if self.neutral_scene else scene, cls)

    def cell_scales(self, history_m: np.ndarray, cls: np.ndarray | None) -> np.ndarray | None:
        """Grid cell multiplier [N] per agent (None: all 1): the class input of the planner.

        Goal model, reward and generator learned pedestrians on 1.5 m cells. A biker at 4 m/s would
        leave that grid and get pedestrian goals; planned on cells scaled by its speed over a
        pedestrian's (``PEDESTRIAN_SPEED_MPS``, clipped to [1, ``MAX_CELL_SCALE``]) its history and
        future span as many cells as a pedestrian's, and the models see the motion they were trained on.
        Pedestrians (and agents of unknown class) keep the 1.5 m grid, so TrajNet results are unchanged."""
        if cls is None:
            return None
        speed = np.linalg.norm(np.nan_to_num(fit_velocity(history_m, 4)), axis=-1)
        return np.where(cls == 0, 1.0, np.clip(speed / PEDESTRIAN_SPEED_MPS, 1.0, MAX_CELL_SCALE))

    def _predict(self, h: np.ndarray, scene: SceneContext | None, cls: np.ndarray | None = None) -> Prediction:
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
        gd, mpp = self.grid_data(hm, scene, self.cell_scales(hm, None if cls is None else cls[ok]))
        cell_px = gd.cell_px
        # CV velocity from the NaN-padded history (world, m/s) -> agent frame, cells per step
        v_world = fit_velocity(hm, 4)  # m/s; also the CV mode's velocity
        rot = rotation(gd.heading)
        v_local = np.einsum("nji,nj->ni", rot, v_world / mpp) / cell_px[:, None] * FORECAST_DT_S
        uniform = scene is None or scene.image is None
        with torch.inference_mode():
            cand = self.sample_candidates(gd, v_local, gen, uniform, None if cls is None else cls[ok])
            c, p, _ = kmeans(cand.flatten(2).double(), torch.ones(cand.shape[:2], dtype=torch.float64), self.k, self.kmeans_iters)
        modes = c.view(len(hm), self.k, HORIZON_STEPS, 2).numpy() * cell_px[:, None, None, None]
        world_px = local_to_world(modes, gd.origin_px, gd.heading)
        traj[ok] = world_px * mpp
        prob[ok] = p.numpy()
        if self.cv_mode:
            if self.still_jitter:
                still = is_still(v_world)
                jitter = self._fallback.predict(hm[still], None).trajectories if still.any() else None
                traj[ok] = self.with_still_jitter(traj[ok], prob[ok], still, jitter, self.still_jitter)
            traj[ok] = self.with_cv_mode(traj[ok], prob[ok], extrapolate(hm, v_world))
        return Prediction(traj, prob)

    @staticmethod
    def with_cv_mode(traj: np.ndarray, prob: np.ndarray, cv_traj: np.ndarray) -> np.ndarray:
        """``traj`` [N, K, 12, 2] m with each agent's least likely mode replaced by its constant-velocity
        extrapolation ``cv_traj`` [N, 12, 2] m (that mode's probability kept: giving it the probability
        with which it was the closest mode on validation made the MPC less careful, MODEL_CARD.md).

        Why: the generator learned pedestrians' speeds, so its roll-outs pull a fast agent's speed
        towards a walker's (in the loop, a 4.5 m/s runner's 3 most likely modes fell 1.3-1.6 m short
        after 1.2 s), while k-means' smallest cluster holds a few stray roll-outs. "It keeps going" is
        the hypothesis the model misses. On TrajNet val it lowered minFDE 11.42 -> 10.88 px
        (MODEL_CARD.md, "The constant-velocity mode")."""
        out = traj.copy()
        out[np.arange(len(out)), np.argmin(prob, axis=1)] = cv_traj
        return out

    @staticmethod
    def with_still_jitter(traj: np.ndarray, prob: np.ndarray, still: np.ndarray, jitter: np.ndarray | None,
                          n: int) -> np.ndarray:
        """``traj`` [N, K, 12, 2] m with the 2nd to (n+1)-th least likely modes of each ``still`` [N]
        agent replaced by its first n ``jitter`` samples [N_still, K, 12, 2] m (the least likely slot is
        left to the CV mode); probabilities are untouched.

        Why: SDD boxes of standing agents wobble by tens of centimetres while the generator's modes
        drift off at walking pace; on validation 6 jitter samples took parked cars from 1.96 to 1.60 px
        minFDE (cv-noise 1.70) and left TrajNet val at 10.87 px (10.88 without)."""
        out = traj.copy()
        if jitter is None or n <= 0:
            return out
        rows = np.nonzero(still)[0]
        slots = np.argsort(prob[rows], axis=1, kind="stable")[:, 1:1 + n]
        out[rows[:, None], slots] = jitter[:, :n]
        return out


def is_still(velocity_mps: np.ndarray) -> np.ndarray:
    """bool [N]: agents whose CV velocity [N, 2] m/s is below ``CV_STILL_SPEED_MPS`` (no velocity: still)."""
    return np.linalg.norm(np.nan_to_num(velocity_mps), axis=-1) < CV_STILL_SPEED_MPS


@contextmanager
def torch_threads(n: int | None):
    """Run the block with ``n`` torch intra-op threads (None: leave the setting alone).

    ``torch.set_num_threads`` is process-global: the previous value is restored on exit, and any
    other thread of the process running torch meanwhile also sees ``n``."""
    if n is None or torch.get_num_threads() == n:
        yield
        return
    prev = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)
