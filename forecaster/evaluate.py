"""Open-loop evaluation of any forecaster on TrajNet-format samples (the `forecaster eval` job)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from forecaster.api import Forecaster, SceneFreeForecaster, safe_predict
from forecaster.registry import load_forecaster
from forecaster.data.scenes import load_onroad_mask, scene_context
from forecaster.data.trajnet import TrajnetSamples
from forecaster.metrics import offroad_fraction, summarize


@dataclass(frozen=True)
class EvalResult:
    """Open-loop figures of one forecaster on one sample set.

    Attributes:
        model, source: forecaster name and the split / CSV evaluated.
        k: modes per sample; samples: trajectories evaluated.
        min_ade_px, min_fde_px, joint_fde_px: pixels (TrajNet convention, minimised over k independently).
        min_ade_m, min_fde_m, joint_fde_m: the same in metres (per-scene scale).
        offroad_rate: share of predicted points off the P2T on-road mask (scenes that have one), or None.
        wall_s, samples_per_s: prediction time.
    """

    model: str
    source: str
    k: int
    samples: int
    min_ade_px: float
    min_fde_px: float
    joint_fde_px: float
    min_ade_m: float
    min_fde_m: float
    joint_fde_m: float
    offroad_rate: float | None
    wall_s: float
    samples_per_s: float

    def as_dict(self) -> dict:
        return asdict(self)


def build_forecaster(name: str, k: int | None = None, seed: int = 0) -> Forecaster:
    """Load by name/path (``forecaster.registry.load_forecaster``; k and seed go where accepted)."""
    return load_forecaster(name, k=k, seed=seed)


def predict_samples(forecaster: Forecaster, samples: TrajnetSamples, data: str | Path | None = None,
                    batch_size: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Predict every sample, scene by scene; returns (trajectories [N,K,12,2] px, probabilities [N,K])."""
    needs_scene = not isinstance(forecaster, SceneFreeForecaster)
    hist_m = samples.history_m
    out_traj: list[np.ndarray | None] = [None] * len(samples)
    out_prob: list[np.ndarray | None] = [None] * len(samples)
    for scene in samples.scenes:
        idx = np.nonzero(samples.scene_id == scene)[0]
        ctx = scene_context(scene, data) if needs_scene else None
        for s in range(0, len(idx), batch_size):
            b = idx[s:s + batch_size]
            pred = safe_predict(forecaster, hist_m[b], ctx, future=samples.future_m[b], classes=samples.classes[b])
            mpp = samples.meters_per_pixel[b][:, None, None, None]
            for j, i in enumerate(b):
                out_traj[i] = pred.trajectories[j] / mpp[j]
                out_prob[i] = pred.probabilities[j]
    ks = {t.shape[0] for t in out_traj}
    if len(ks) != 1:
        raise ValueError(f"forecaster {forecaster.name!r} returned different K across batches: {sorted(ks)}")
    return np.stack(out_traj), np.stack(out_prob)


def offroad_rate(traj_px: np.ndarray, samples: TrajnetSamples, data: str | Path | None = None) -> float | None:
    """Share of predicted points off the on-road mask, over the scenes that have one."""
    off, total = 0.0, 0
    for scene in samples.scenes:
        mask = load_onroad_mask(scene, data)
        if mask is None:
            continue
        pts = traj_px[samples.scene_id == scene]
        off += offroad_fraction(pts, mask) * pts[..., 0].size
        total += pts[..., 0].size
    return off / total if total else None


def evaluate(forecaster: Forecaster, samples: TrajnetSamples, data: str | Path | None = None,
             source: str = "") -> tuple[EvalResult, np.ndarray, np.ndarray]:
    """Run and score one forecaster; returns (result, trajectories px, probabilities)."""
    t0 = time.perf_counter()
    traj_px, prob = predict_samples(forecaster, samples, data)
    wall = time.perf_counter() - t0
    px = summarize(traj_px, samples.future_px)
    m = summarize(traj_px * samples.meters_per_pixel[:, None, None, None], samples.future_m)
    res = EvalResult(
        model=getattr(forecaster, "name", type(forecaster).__name__), source=source or samples.source, k=px.k,
        samples=px.samples, min_ade_px=px.min_ade, min_fde_px=px.min_fde, joint_fde_px=px.joint_fde,
        min_ade_m=m.min_ade, min_fde_m=m.min_fde, joint_fde_m=m.joint_fde,
        offroad_rate=offroad_rate(traj_px, samples, data), wall_s=wall, samples_per_s=len(samples) / max(wall, 1e-9),
    )
    return res, traj_px, prob


def format_table(results: list[EvalResult]) -> str:
    """A plain-text table of eval results."""
    head = f"{'model':<12}{'K':>4}{'samples':>9}{'minADE px':>11}{'minFDE px':>11}{'jointFDE px':>13}{'minADE m':>10}{'minFDE m':>10}{'off-road':>10}{'wall s':>8}"
    rows = [head, "-" * len(head)]
    for r in results:
        off = "-" if r.offroad_rate is None else f"{r.offroad_rate:.3f}"
        rows.append(f"{r.model:<12}{r.k:>4}{r.samples:>9}{r.min_ade_px:>11.2f}{r.min_fde_px:>11.2f}{r.joint_fde_px:>13.2f}"
                    f"{r.min_ade_m:>10.3f}{r.min_fde_m:>10.3f}{off:>10}{r.wall_s:>8.2f}")
    return "\n".join(rows)
