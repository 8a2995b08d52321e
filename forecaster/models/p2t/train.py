"""Training of the goal model (cross-entropy to the true goal cell) and the reward model
(max-ent deep IRL), with flip augmentation, resumable checkpoints and selection on val.

``forecaster train p2t-goal|p2t-reward --epochs E --out FILE.pt`` calls :func:`train`.
The best epoch on the validation split is written to ``--out``; the resumable state (last
epoch, optimiser) lives next to the cache (``<cache>/p2t/ckpt/<out name>.ckpt``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from forecaster.checkpoint import load_checked
from tqdm import tqdm

from forecaster.models.p2t.dataset import GridData, cache_dir, load_grid_data
from forecaster.models.p2t.goal import GoalModel, best_of_k_distance, goal_nll, sample_goals
from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.reward import RewardModel, irl_loss, path_goals

KINDS = ("goal", "reward")
WEIGHTS_DIR = Path(__file__).resolve().parents[2] / "weights"


def default_weights(kind: str) -> Path:
    """Committed weights of a part: forecaster/weights/p2t_<kind>.pt."""
    return WEIGHTS_DIR / f"p2t_{kind}.pt"


@dataclass
class TrainConfig:
    """Attributes: kind (goal | reward), grid, features (rgb | seg | both), epochs, batch, lr,
    clip (gradient norm), augment (random row flips), seed, width/hidden (network sizes),
    max_train (cap on training agents, for smoke runs; 0 = all), padding (scene FCN padding) and
    motion (``map`` | ``bias``), prior_weight / prior_reward (reward only: L2 pull of every cell's
    reward towards prior_reward, see :func:`~forecaster.models.p2t.reward.irl_loss`), scene_init
    (reward only: a goal-model checkpoint whose scene FCN initialises this one, see
    :func:`init_scene_from_goal`), see :class:`~forecaster.models.p2t.encoders.SceneMotionModel`."""

    kind: str = "goal"
    grid: GridSpec = field(default_factory=GridSpec)
    features: str = "seg"
    epochs: int = 8
    batch: int = 32
    lr: float = 1e-3
    clip: float = 10.0
    augment: bool = True
    seed: int = 0
    width: int = 32
    hidden: int = 64
    max_train: int = 0
    padding: str = "zeros"
    motion: str = "map"
    prior_weight: float = 0.0
    prior_reward: float = -4.0
    scene_init: str = ""

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["grid"] = self.grid.as_dict()
        return d


def beside(out: str | Path, path: str) -> Path:
    """``path`` as given, or next to ``out`` when it is a relative name found there (pipeline configs
    name earlier stages by file name, so the recorded config does not depend on the output folder)."""
    p = Path(path)
    near = Path(out).parent / p
    return near if not p.is_absolute() and near.is_file() else p


def build_model(kind: str, grid: GridSpec, features: str, width: int = 32, hidden: int = 64,
                padding: str = "zeros", motion: str = "map"):
    if kind not in KINDS:
        raise ValueError(f"unknown p2t model kind {kind!r}; expected one of {KINDS}")
    cls = GoalModel if kind == "goal" else RewardModel
    return cls(grid, features, width, hidden, padding, motion)


def model_from_checkpoint(ck: dict, where: str):
    """A goal/reward model in eval mode from a checkpoint dict (``kind``, ``config``, ``state_dict``)."""
    cfg = ck["config"]
    model = build_model(ck["kind"], GridSpec(**cfg["grid"]), cfg["features"], cfg["width"], cfg["hidden"],
                        cfg.get("padding", "zeros"), cfg.get("motion", "map"))
    load_checked(model, ck["state_dict"], where)  # a mismatch names the tensor
    return model.eval()


def load_model(path: str | Path):
    """(model in eval mode, checkpoint dict) from a weights file written by :func:`train`."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    return model_from_checkpoint(ck, str(path)), ck


def to_tensors(gd: GridData, idx: np.ndarray) -> dict[str, torch.Tensor]:
    return {
        "crops": torch.from_numpy(gd.crops[idx]), "hist": torch.from_numpy(gd.hist[idx]),
        "goal": torch.from_numpy(gd.goal[idx]), "paths": torch.from_numpy(gd.paths[idx]),
    }


def flip_rows(batch: dict[str, torch.Tensor], mask: torch.Tensor, size: int) -> dict[str, torch.Tensor]:
    """Mirror the agent frame (y -> -y) for rows in ``mask``: crops, history, goal and path cells."""
    out = dict(batch)
    m = mask
    out["crops"] = torch.where(m[:, None, None, None], batch["crops"].flip(-2), batch["crops"])
    hist = batch["hist"].clone()
    hist[m, :, 1] = -hist[m, :, 1]
    out["hist"] = hist

    def flip_cells(c: torch.Tensor) -> torch.Tensor:
        r, col = c // size, c % size
        f = (size - 1 - r) * size + col
        mm = m.view(-1, *([1] * (c.ndim - 1)))
        return torch.where(mm & (c >= 0), f, c)

    out["goal"] = flip_cells(batch["goal"])
    out["paths"] = flip_cells(batch["paths"])
    return out


def step_loss(model, kind: str, batch: dict[str, torch.Tensor], grid: GridSpec,
              prior: tuple[float, float] = (0.0, -4.0)) -> tuple[torch.Tensor, dict]:
    if kind == "goal":
        nll = goal_nll(model(batch["crops"], batch["hist"]), batch["goal"])
        return nll.mean(), {"nll": float(nll.detach().mean())}
    reward = model(batch["crops"], batch["hist"])
    return irl_loss(reward, batch["paths"], path_goals(batch["paths"]), grid.centre_index, *prior)


@torch.no_grad()
def init_scene_from_goal(model, goal_path: str | Path, gd: GridData, idx: np.ndarray, mean: float = -3.5) -> None:
    """Start the reward's scene FCN from the goal model's (issue 14).

    Why: the goal model's scene map follows the walkways (it is trained on where agents end up, a
    strong signal), while the IRL gradient on the scene is weak: with 12-step futures on 1.5 m
    cells, under a uniform reward only ~7% of the expected visitation falls on non-walkable cells
    (val), where the expert goes 15% less often. Trained from scratch the scene branch learned a
    smooth large-scale map; started from the goal FCN, the IRL fine-tunes walkway-shaped features.
    The last 1 x 1 layer is rescaled so that on ``idx`` the scene map has mean ``mean`` (near the
    best uniform reward) and unit spatial standard deviation.
    """
    ck = torch.load(goal_path, map_location="cpu", weights_only=False)
    if ck.get("kind") != "goal" or ck["config"]["features"] != model.features:
        raise ValueError(f"{goal_path}: scene_init needs a goal checkpoint with features {model.features!r}, "
                         f"got kind={ck.get('kind')!r} features={ck['config'].get('features')!r}")
    state = {k.removeprefix("scene."): v for k, v in ck["state_dict"].items() if k.startswith("scene.")}
    model.scene.load_state_dict(state)
    s = model.scene(torch.from_numpy(gd.crops[idx]))[:, 0]
    std = float(s.std((1, 2)).mean().clamp(min=1e-3))
    last = model.scene.net[-1]
    last.weight /= std
    last.bias.copy_((last.bias - s.mean()) / std + mean)


def reward_subset(gd: GridData) -> np.ndarray:
    """Indices used for the reward model: stationary agents (expert path of one cell) dropped."""
    return np.nonzero(gd.path_len >= 2)[0]


@torch.no_grad()
def validate(model, kind: str, gd: GridData, grid: GridSpec, batch: int = 256, k: int = 20, seed: int = 0) -> dict:
    """Goal: mean NLL and best-of-k distance (px). Reward: mean expert-path log-likelihood."""
    model.eval()
    idx_all = np.arange(len(gd)) if kind == "goal" else reward_subset(gd)
    gen = torch.Generator().manual_seed(seed)
    nll, best, ll = [], [], []
    for s in range(0, len(idx_all), batch):
        idx = idx_all[s:s + batch]
        b = to_tensors(gd, idx)
        if kind == "goal":
            lp = model(b["crops"], b["hist"])
            nll.append(goal_nll(lp, b["goal"]).numpy())
            goals = sample_goals(lp, k, gen).numpy()
            best.append(best_of_k_distance(goals, gd.fut[idx, -1], grid.size, gd.cell_px[idx]))
        else:
            _, info = step_loss(model, kind, b, grid)
            ll.append(info["expert_ll"] * len(idx))
    model.train()
    if kind == "goal":
        return {"nll": float(np.concatenate(nll).mean()), f"best_of_{k}_px": float(np.concatenate(best).mean())}
    return {"expert_ll": float(np.sum(ll) / len(idx_all))}


def _score(kind: str, val: dict) -> float:
    """Lower is better: goal NLL, or negative expert log-likelihood."""
    return val["nll"] if kind == "goal" else -val["expert_ll"]


def train(cfg: TrainConfig, out: str | Path, data=None, resume: bool = True, log=sys.stderr) -> dict:
    """Train, validate every epoch, keep the best on val in ``out``; returns the summary dict.

    Long because it is one training loop (epochs, validation, best-on-val checkpoint, resumable state) whose steps share state."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = Path(out)
    t_start = time.perf_counter()
    train_gd = load_grid_data("train", cfg.grid, data)
    val_gd = load_grid_data("val", cfg.grid, data)
    idx_train = np.arange(len(train_gd)) if cfg.kind == "goal" else reward_subset(train_gd)
    if cfg.max_train:
        idx_train = rng.permutation(idx_train)[:cfg.max_train]
    model = build_model(cfg.kind, cfg.grid, cfg.features, cfg.width, cfg.hidden, cfg.padding, cfg.motion)
    if cfg.scene_init:
        init_scene_from_goal(model, beside(out, cfg.scene_init), train_gd, idx_train[:256])
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    ckpt_path = cache_dir() / "ckpt" / f"{out.stem}.ckpt"
    ckpt_path.parent.mkdir(parents=True, exist_ok=True)
    start_epoch, history, best = 0, [], None
    if resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        same = {k: v for k, v in ck["train_config"].items() if k != "epochs"} == \
            {k: v for k, v in cfg.as_dict().items() if k != "epochs"}
        if same:  # --epochs may grow: training goes on from the last epoch
            model.load_state_dict(ck["state_dict"])
            opt.load_state_dict(ck["optimizer"])
            start_epoch, history, best = ck["epoch"], ck["history"], ck["best"]
            rng = np.random.default_rng(cfg.seed + start_epoch)
            print(f"p2t: resuming {cfg.kind} from {ckpt_path} at epoch {start_epoch}", file=log)
        else:
            print(f"p2t: ignoring {ckpt_path} (different training config)", file=log)
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        model.train()
        perm = rng.permutation(idx_train)
        losses = []
        bar = tqdm(range(0, len(perm), cfg.batch), desc=f"p2t-{cfg.kind} epoch {epoch + 1}/{cfg.epochs}",
                   file=log, mininterval=10.0, leave=False)
        for s in bar:
            b = to_tensors(train_gd, perm[s:s + cfg.batch])
            if cfg.augment:
                b = flip_rows(b, torch.from_numpy(rng.random(len(b["goal"])) < 0.5), cfg.grid.size)
            loss, info = step_loss(model, cfg.kind, b, cfg.grid, (cfg.prior_weight, cfg.prior_reward))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
            opt.step()
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{np.mean(losses[-50:]):.3f}", refresh=False)
        val = validate(model, cfg.kind, val_gd, cfg.grid, seed=cfg.seed)
        rec = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "val": val, "epoch_s": time.perf_counter() - t0}
        history.append(rec)
        print(f"p2t-{cfg.kind} epoch {epoch + 1}: train {rec['train_loss']:.4f} val {json.dumps(val)} ({rec['epoch_s']:.0f} s)",
              file=log, flush=True)
        if best is None or _score(cfg.kind, val) < _score(cfg.kind, best["val"]):
            best = {"epoch": epoch + 1, "val": val}
            _save_weights(out, cfg, model, best, history, time.perf_counter() - t_start)
        torch.save({"train_config": cfg.as_dict(), "state_dict": model.state_dict(), "optimizer": opt.state_dict(),
                    "epoch": epoch + 1, "history": history, "best": best}, ckpt_path)
    summary = {"kind": cfg.kind, "out": str(out), "best": best, "history": history,
               "train_agents": int(len(idx_train)), "wall_s": time.perf_counter() - t_start}
    if out.is_file():  # refresh the history (and the config: --epochs may have grown) stored with the best weights
        ck = torch.load(out, map_location="cpu", weights_only=False)
        ck["history"], ck["train_config"] = history, cfg.as_dict()
        torch.save(ck, out)
    return summary


def _save_weights(out: Path, cfg: TrainConfig, model, best: dict, history: list, wall_s: float) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    torch.save({"kind": cfg.kind, "config": model.config(), "train_config": cfg.as_dict(), "state_dict": model.state_dict(),
                "best": best, "history": history, "wall_s_at_save": wall_s}, tmp)
    tmp.replace(out)
