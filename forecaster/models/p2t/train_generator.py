"""Two-stage training of the trajectory generator (``forecaster train p2t-generator``).

Stage 1 (pre-training): decode the expert plan (the future's grid path) into one trajectory,
regression loss (mean Euclidean displacement in cells + half the final displacement).
Stage 2 (fine-tuning): decode K plans sampled from the planner (goal heatmap -> soft VI ->
roll-out), each with its own noise z, best-of-K loss (min over k of ADE, plus half the min over k
of FDE: the two minima are taken independently, like the benchmark's metric).

The planner's outputs (per-cell features and 20 sampled plans per agent) are computed once per
split and cached under ``$LOOPCAST_CACHE/p2t/gen`` (keyed on the planner weights' hashes).
Selection: after every epoch the generator is scored on val (K sampled plans decoded directly,
minADE + minFDE in pixels); the best is written to ``--out`` together with a snapshot of the
goal and reward models it was trained with. The resumable state (stage, epoch, optimiser) lives
in ``$LOOPCAST_CACHE/p2t/ckpt/<out name>.ckpt``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from forecaster.models.p2t.dataset import GridData, cache_dir, load_grid_data
from forecaster.models.p2t.generator import AGENT_CLASSES, MAX_WAYPOINTS, GeneratorConfig, TrajectoryGenerator, cv_velocity_cells, waypoints_from_paths
from forecaster.models.p2t.grid import fill_history
from forecaster.models.p2t.kmeans import kmeans
from forecaster.models.p2t.plans import PlannerModels
from forecaster.models.p2t.train import WEIGHTS_DIR, beside

PLAN_GOALS = 20


def default_generator_weights() -> Path:
    return WEIGHTS_DIR / "p2t_generator.pt"


@dataclass
class GenTrainConfig:
    """Attributes: pre_epochs / ft_epochs (stage 1 / stage 2 epochs), batch (agents per step),
    lr_pre / lr_ft (Adam), k (plans per agent in the best-of-K loss), fde_weight, clip, augment
    (mirror flips), short_hist (probability of truncating a training history, so NaN-padded
    histories are seen), seed, max_train (cap on agents, smoke runs), cluster_m (0: the best-of-K
    loss is over k decoded plans; > 0: cluster_m plans are decoded per agent and k-means'd to k
    centroids, as at inference, and the best-of-K loss is over the centroids, the authors'
    fine-tuning), init (start stage 2 from these generator weights, skipping stage 1; a class-free
    init gets a zero class embedding), class_windows (also train on the non-pedestrian windows of
    the annotated train videos, ``class_stride`` steps apart, and select on the validation videos'
    ones too; needs ``model.classes``), class_lr_scale (learning-rate factor of the class embedding,
    which starts from zero), model."""

    pre_epochs: int = 4
    ft_epochs: int = 6
    batch: int = 64
    lr_pre: float = 1e-3
    lr_ft: float = 3e-4
    k: int = 20
    fde_weight: float = 0.5
    clip: float = 5.0
    augment: bool = True
    short_hist: float = 0.1
    seed: int = 0
    max_train: int = 0
    cluster_m: int = 0
    init: str = ""
    class_windows: bool = False
    class_stride: int = 2
    class_lr_scale: float = 10.0
    model: GeneratorConfig = field(default_factory=GeneratorConfig)

    def __post_init__(self) -> None:
        if self.class_windows and not self.model.classes:
            raise ValueError("p2t-generator: class_windows needs a class input (model.classes > 0)")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.as_dict()
        return d


VAL_CLASS_STRIDE = 4  # steps between the starts of validation class windows
MIN_CLASS_WINDOWS = 20  # validation windows a class needs to count in the selection score


def normalised_train_config(saved: dict) -> dict:
    """A checkpoint's ``train_config`` with keys added since it was written at their defaults (it was
    trained at them: e.g. ``class_windows`` and ``model.classes`` did not exist before issue 14's classes)."""
    d = dict(saved)
    model = GeneratorConfig(**d.pop("model", {}))
    return GenTrainConfig(model=model, **d).as_dict()


@dataclass
class SplitData:
    """Grid data of a split plus the planner's outputs: feats float16 [N, F, s, s], plans int16 [N, 20, L],
    cls int64 [N] agent-class indices (``generator.AGENT_CLASSES``; all 0 = Pedestrian for TrajNet)."""

    gd: GridData
    feats: np.ndarray
    plans: np.ndarray
    cls: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.cls is None:
            self.cls = np.zeros(len(self.gd), np.int64)


def concat_splits(a: SplitData, b: SplitData) -> SplitData:
    """``a``'s agents then ``b``'s (plans padded to the longer path length)."""
    from dataclasses import fields

    gd = GridData(**{f.name: np.concatenate([getattr(a.gd, f.name), getattr(b.gd, f.name)]) for f in fields(GridData)})
    length = max(a.plans.shape[2], b.plans.shape[2])
    pad = [np.pad(p.plans, ((0, 0), (0, 0), (0, length - p.plans.shape[2])), constant_values=-1) for p in (a, b)]
    return SplitData(gd, np.concatenate([a.feats, b.feats]), np.concatenate(pad), np.concatenate([a.cls, b.cls]))


def prepare_class_split(split: str, planner: PlannerModels, data=None, log=sys.stderr, seed: int = 0,
                        stride: int = VAL_CLASS_STRIDE) -> SplitData:
    """The non-pedestrian windows of ``split``'s annotated videos (:mod:`forecaster.models.p2t.class_data`), planned."""
    from forecaster.models.p2t.class_data import load_class_grid_data

    gd, cls, tag = load_class_grid_data(split, planner.grid, data, stride)
    sd = _planned(gd, f"classes_{split}_{tag}", planner, log, seed)
    return SplitData(sd.gd, sd.feats, sd.plans, cls)


def prepare_split(split: str, planner: PlannerModels, data=None, log=sys.stderr, seed: int = 0) -> SplitData:
    return _planned(load_grid_data(split, planner.grid, data), split, planner, log, seed)


def _planned(gd: GridData, split: str, planner: PlannerModels, log, seed: int) -> SplitData:
    """``gd`` with the planner's features and 20 sampled plans per agent, cached on the planner weights' hashes."""
    src = planner.source
    key = f"{split}_{planner.grid.tag()}_{src.get('goal_sha1', 'x')}_{src.get('reward_sha1', 'x')}_s{seed}"
    path = cache_dir() / "gen" / f"{key}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_file():
        with np.load(path) as z:
            if len(z["plans"]) == len(gd):
                return SplitData(gd, z["feats"], z["plans"])
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    feats, plans = [], []
    for s in tqdm(range(0, len(gd), 256), desc=f"p2t-generator: planning {split}", file=log, mininterval=10.0):
        p = planner.plan(gd.select(np.arange(s, min(s + 256, len(gd)))), PLAN_GOALS, 1, gen)
        feats.append(p.feats.half().numpy())
        plans.append(p.paths.to(torch.int16).numpy())
    out = SplitData(gd, np.concatenate(feats), np.concatenate(plans))
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, feats=out.feats, plans=out.plans)
    tmp.replace(path)
    print(f"p2t-generator: planned {len(gd)} {split} agents in {time.perf_counter() - t0:.0f} s -> {path}", file=log, flush=True)
    return out


def _flip_cells(c: torch.Tensor, flip: torch.Tensor, size: int) -> torch.Tensor:
    r, col = c // size, c % size
    f = (size - 1 - r) * size + col
    m = flip.view(-1, *([1] * (c.ndim - 1)))
    return torch.where(m & (c >= 0), f, c)


def make_batch(sd: SplitData, idx: np.ndarray, size: int, rng: np.random.Generator | None, cfg: GenTrainConfig) -> dict:
    """Tensors of one batch; with ``rng`` random flips and short histories are applied."""
    hist = sd.gd.hist[idx].astype(np.float64)
    fut = sd.gd.fut[idx].astype(np.float64)
    nan_hist = hist.copy()
    if rng is not None and cfg.short_hist > 0:
        short = np.nonzero(rng.random(len(idx)) < cfg.short_hist)[0]
        for i, n in zip(short, rng.integers(1, 7, len(short))):
            nan_hist[i, :n] = np.nan
            hist[i] = fill_history(nan_hist[i:i + 1])[0]  # as at inference
    flip = torch.zeros(len(idx), dtype=torch.bool)
    if rng is not None and cfg.augment:
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
    fl = flip.numpy()
    for a in (hist, fut, nan_hist):
        a[fl, :, 1] *= -1
    cv = cv_velocity_cells(nan_hist)
    feats = torch.from_numpy(sd.feats[idx]).float()
    feats = torch.where(flip[:, None, None, None], feats.flip(-2), feats)
    return {"hist": torch.from_numpy(hist).float(), "fut": torch.from_numpy(fut).float(), "cv": torch.from_numpy(cv).float(),
            "cls": torch.from_numpy(sd.cls[idx]),
            "feats": feats, "expert": _flip_cells(torch.from_numpy(sd.gd.paths[idx][:, :MAX_WAYPOINTS]), flip, size),
            "plans": _flip_cells(torch.from_numpy(sd.plans[idx].astype(np.int64)), flip, size)}


def decode_batch(model: TrajectoryGenerator, b: dict, paths: torch.Tensor, size: int, z: torch.Tensor) -> torch.Tensor:
    """paths [B, M, L] -> trajectories [B, M, T, 2]."""
    bsz, m = paths.shape[:2]
    agent = torch.arange(bsz).repeat_interleave(m)
    xy, f, mask = waypoints_from_paths(paths.reshape(bsz * m, -1), b["feats"], agent, size)
    traj, _ = model(b["hist"], b["cv"], agent, xy, f, mask, z, b["cls"])
    return traj.view(bsz, m, *traj.shape[1:])


def clustered(traj: torch.Tensor, k: int, iters: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """(centroids [B, k, T, 2], valid [B, k]) of decoded trajectories [B, M, T, 2]; the assignment is
    k-means on detached values, the centroids are differentiable means of their members."""
    b, m, t, _ = traj.shape
    flat = traj.reshape(b, m, -1)
    with torch.no_grad():
        _, _, assign = kmeans(flat.detach().double(), torch.ones((b, m), dtype=torch.float64), k, iters)
    onehot = torch.nn.functional.one_hot(assign, k).to(traj.dtype)
    mass = onehot.sum(1)
    cent = torch.einsum("bmk,bmd->bkd", onehot, flat) / mass.clamp(min=1)[..., None]
    return cent.view(b, k, t, 2), mass > 0


def losses(traj: torch.Tensor, fut: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(ADE [B, M], FDE [B, M]) in cells."""
    d = (traj - fut[:, None]).norm(dim=-1)
    return d.mean(-1), d[..., -1]


@torch.no_grad()
def validate(model: TrajectoryGenerator, sd: SplitData, size: int, cfg: GenTrainConfig, batch: int = 128) -> dict:
    """Val minADE/minFDE (px) of K sampled plans decoded directly (seeded z; with ``cluster_m``: of the
    k-means centroids of cluster_m decoded plans), and the expert-plan ADE (px)."""
    model.eval()
    gen = torch.Generator().manual_seed(1234)
    ade, fde, eade = [], [], []
    for s in range(0, len(sd.gd), batch):
        idx = np.arange(s, min(s + batch, len(sd.gd)))
        b = make_batch(sd, idx, size, None, cfg)
        cell = torch.from_numpy(sd.gd.cell_px[idx]).float()[:, None]
        k = min(cfg.k, b["plans"].shape[1])
        if cfg.cluster_m:  # as at inference: cluster_m decoded plans k-means'd to k
            sel = torch.randint(0, b["plans"].shape[1], (len(idx), cfg.cluster_m), generator=gen)
            paths = b["plans"].gather(1, sel[..., None].expand(-1, -1, b["plans"].shape[2]))
            z = torch.randn((len(idx) * cfg.cluster_m, cfg.model.noise), generator=gen)
            traj, valid = clustered(decode_batch(model, b, paths, size, z), k)
            a, f = losses(traj, b["fut"])
            a, f = a.masked_fill(~valid, 1e6), f.masked_fill(~valid, 1e6)
        else:
            z = torch.randn((len(idx) * k, cfg.model.noise), generator=gen)
            a, f = losses(decode_batch(model, b, b["plans"][:, :k], size, z), b["fut"])
        ade.append((a.min(1).values[:, None] * cell)[:, 0])
        fde.append((f.min(1).values[:, None] * cell)[:, 0])
        e, _ = losses(decode_batch(model, b, b["expert"][:, None], size, torch.zeros((len(idx), cfg.model.noise))), b["fut"])
        eade.append(e[:, 0] * cell[:, 0])
    model.train()
    ade_all, fde_all = torch.cat(ade), torch.cat(fde)
    r = {"min_ade_px": float(ade_all.mean()), "min_fde_px": float(fde_all.mean()),
         "expert_ade_px": float(torch.cat(eade).mean())}
    # the score is the mean over the classes with >= MIN_CLASS_WINDOWS windows (each counts once,
    # whatever its windows; rarer classes are reported, not selected on: 3 carts are noise)
    classes = np.unique(sd.cls)
    per = {AGENT_CLASSES[c]: {"n": int((sd.cls == c).sum()), "min_ade_px": float(ade_all[sd.cls == c].mean()),
                              "min_fde_px": float(fde_all[sd.cls == c].mean())} for c in classes}
    scored = [v for v in per.values() if v["n"] >= MIN_CLASS_WINDOWS] or list(per.values())
    r["score"] = float(np.mean([v["min_ade_px"] + v["min_fde_px"] for v in scored]))
    if len(classes) > 1:
        r["per_class"] = per
    return r


def train_generator(cfg: GenTrainConfig, out: str | Path | None = None, data=None, resume: bool = True,
                    planner: PlannerModels | None = None, log=sys.stderr) -> dict:
    """Both stages; keeps the best epoch on val in ``out``; returns a summary dict.

    Long because it is one training loop with two stages, validation, checkpointing and resumption; the steps share state."""
    torch.manual_seed(cfg.seed)
    out = Path(out or default_generator_weights())
    t_start = time.perf_counter()
    planner = planner or PlannerModels.from_files()
    size = planner.grid.size
    train_sd, val_sds = training_data(cfg, planner, data, log)
    rng = np.random.default_rng(cfg.seed)
    idx_train = np.arange(len(train_sd.gd))
    if cfg.max_train:
        idx_train = rng.permutation(idx_train)[:cfg.max_train]
    model = TrajectoryGenerator(cfg.model)
    opt = make_optimizer(model, cfg.lr_pre, cfg)
    ckpt_path = cache_dir() / "ckpt" / f"{out.stem}.ckpt"
    ckpt_path.parent.mkdir(parents=True, exist_ok=True)
    start, history, best = 0, [], None
    if resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        ignore = ("pre_epochs", "ft_epochs")
        same = {k: v for k, v in normalised_train_config(ck["train_config"]).items() if k not in ignore} == \
            {k: v for k, v in cfg.as_dict().items() if k not in ignore} and ck["planner_source"] == planner.source
        if same and ck["pre_epochs"] == cfg.pre_epochs:  # --ft-epochs may grow: training goes on
            model.load_state_dict(ck["state_dict"])
            opt = make_optimizer(model, cfg.lr_pre if ck["epoch"] < cfg.pre_epochs else cfg.lr_ft, cfg)
            opt.load_state_dict(ck["optimizer"])
            start, history, best = ck["epoch"], ck["history"], ck["best"]
            print(f"p2t-generator: resuming from {ckpt_path} at epoch {start}", file=log)
        else:
            print(f"p2t-generator: ignoring {ckpt_path} (different training config or planner)", file=log)
    if cfg.init and start == 0:
        ck = torch.load(beside(out, cfg.init), map_location="cpu", weights_only=False)
        missing, unexpected = model.load_state_dict(ck["state_dict"], strict=False)
        if unexpected or set(missing) - {"class_emb.weight"}:
            raise ValueError(f"p2t-generator: {cfg.init} does not fit this generator (missing {missing}, unexpected {unexpected})")
        start = cfg.pre_epochs
        opt = make_optimizer(model, cfg.lr_ft, cfg)
        print(f"p2t-generator: stage 2 from {cfg.init} (stage 1 skipped)", file=log)
    total = cfg.pre_epochs + cfg.ft_epochs
    for epoch in range(start, total):
        stage = "pretrain" if epoch < cfg.pre_epochs else "finetune"
        if epoch == cfg.pre_epochs and not (cfg.init and epoch == start):  # stage 2 starts: fresh optimiser at the fine-tuning rate
            opt = make_optimizer(model, cfg.lr_ft, cfg)
        t0 = time.perf_counter()
        model.train()
        erng = np.random.default_rng(cfg.seed + 1000 * epoch)
        perm = erng.permutation(idx_train)
        run = []
        bar = tqdm(range(0, len(perm), cfg.batch), desc=f"p2t-generator {stage} epoch {epoch + 1}/{total}", file=log,
                   mininterval=10.0, leave=False)
        for s in bar:
            idx = perm[s:s + cfg.batch]
            b = make_batch(train_sd, idx, size, erng, cfg)
            if stage == "pretrain":
                z = torch.zeros((len(idx), cfg.model.noise))
                a, f = losses(decode_batch(model, b, b["expert"][:, None], size, z), b["fut"])
                loss = a.mean() + cfg.fde_weight * f.mean()
            else:
                m = cfg.cluster_m or cfg.k
                sel = torch.from_numpy(erng.integers(0, b["plans"].shape[1], (len(idx), m)))
                paths = b["plans"].gather(1, sel[..., None].expand(-1, -1, b["plans"].shape[2]))
                z = torch.from_numpy(erng.standard_normal((len(idx) * m, cfg.model.noise))).float()
                traj = decode_batch(model, b, paths, size, z)
                if cfg.cluster_m:
                    traj, valid = clustered(traj, cfg.k)
                    a, f = losses(traj, b["fut"])
                    a, f = a.masked_fill(~valid, 1e6), f.masked_fill(~valid, 1e6)
                else:
                    a, f = losses(traj, b["fut"])
                loss = a.min(1).values.mean() + cfg.fde_weight * f.min(1).values.mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
            opt.step()
            run.append(float(loss.detach()))
            bar.set_postfix(loss=f"{np.mean(run[-50:]):.3f}", refresh=False)
        val = {name: validate(model, sd, size, cfg) for name, sd in val_sds.items()}
        rec = {"epoch": epoch + 1, "stage": stage, "train_loss": float(np.mean(run)), **history_val(val),
               "epoch_s": time.perf_counter() - t0}
        val = rec["val"]
        history.append(rec)
        print(f"p2t-generator epoch {epoch + 1} ({stage}): train {rec['train_loss']:.4f} val {json.dumps(val)} "
              f"({rec['epoch_s']:.0f} s)", file=log, flush=True)
        # selection on val: the best fine-tuned epoch (pre-trained epochs only while none is fine-tuned)
        better = best is None or (stage == "finetune" and best["stage"] == "pretrain") or \
            (stage == best["stage"] and val["score"] < best["val"]["score"])
        if better:
            best = {"epoch": epoch + 1, "stage": stage, "val": val}
            save_generator(out, cfg, model, planner, best, history, time.perf_counter() - t_start)
        torch.save({"train_config": cfg.as_dict(), "planner_source": planner.source, "pre_epochs": cfg.pre_epochs,
                    "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1,
                    "history": history, "best": best}, ckpt_path)
    if out.is_file():  # the full history and the config this run ended with (--ft-epochs may have grown)
        ck = torch.load(out, map_location="cpu", weights_only=False)
        ck["history"], ck["train_config"] = history, cfg.as_dict()
        torch.save(ck, out)
    return {"out": str(out), "best": best, "train_agents": int(len(idx_train)), "wall_s": time.perf_counter() - t_start,
            "history": history}


def training_data(cfg: GenTrainConfig, planner: PlannerModels, data, log) -> tuple[SplitData, dict[str, SplitData]]:
    """(train, {name: validation set}): TrajNet train / val, plus the class windows when ``cfg.class_windows``."""
    train_sd = prepare_split("train", planner, data, log)
    val_sds = {"val": prepare_split("val", planner, data, log)}
    if cfg.class_windows:
        train_sd = concat_splits(train_sd, prepare_class_split("train", planner, data, log, stride=cfg.class_stride))
        val_sds["val_classes"] = prepare_class_split("val", planner, data, log)
    return train_sd, val_sds


def history_val(val: dict) -> dict:
    """History entries of the validation sets ``val`` ({name: figures}): ``val`` is the TrajNet-val
    figures with the selection ``score`` (the sum over the sets), ``val_classes`` the class windows'
    figures (per class too) when there are any."""
    rec = {"val": {**val["val"], "score": sum(v["score"] for v in val.values())}}
    if "val_classes" in val:
        rec["val_classes"] = val["val_classes"]
    return rec


def make_optimizer(model: TrajectoryGenerator, lr: float, cfg: GenTrainConfig) -> torch.optim.Adam:
    """Adam at ``lr``; the class embedding (new, zero-initialised) at ``lr * class_lr_scale``."""
    emb = [p for n, p in model.named_parameters() if n.startswith("class_emb.")]
    rest = [p for n, p in model.named_parameters() if not n.startswith("class_emb.")]
    groups = [{"params": rest, "lr": lr}] + ([{"params": emb, "lr": lr * cfg.class_lr_scale}] if emb else [])
    return torch.optim.Adam(groups, lr=lr)


def save_generator(out: Path, cfg: GenTrainConfig, model: TrajectoryGenerator, planner: PlannerModels, best: dict,
                   history: list, wall_s: float) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    torch.save({"kind": "generator", "config": model.cfg.as_dict(), "state_dict": model.state_dict(),
                "grid": planner.grid.as_dict(), "planner": planner.snapshot(), "train_config": cfg.as_dict(),
                "best": best, "history": history, "wall_s_at_save": wall_s,
                "init_chain": init_chain(str(beside(out, cfg.init)) if cfg.init else "")}, tmp)
    tmp.replace(out)


def init_chain(init: str) -> list[dict]:
    """The earlier stages a generator was started from (``--init``), oldest first: each with its
    file, SHA-1, exact training config, full history and best epoch, so one checkpoint tells its whole training."""
    if not init:
        return []
    ck = torch.load(init, map_location="cpu", weights_only=False)
    from forecaster.models.p2t.plans import file_sha1

    return [*ck.get("init_chain", []), {"file": Path(init).name, "sha1": file_sha1(init), "train_config": ck.get("train_config"),
                                        "history": ck.get("history"), "best": ck.get("best")}]
