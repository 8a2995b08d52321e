"""Open-loop forecasting metrics (DESIGN.md): minADE_K, minFDE_K (independent and joint), off-road rate.

One implementation, used by the CLI, the benchmark, the closed-loop report and the tests.
Units follow the inputs: pixels for the TrajNet benchmark, metres elsewhere.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def displacement(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Euclidean error [N, K, T] of predictions [N, K, T, 2] against truth [N, T, 2]."""
    pred = np.asarray(pred, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if pred.ndim != 4 or truth.ndim != 3 or pred.shape[0] != truth.shape[0] or pred.shape[2:] != truth.shape[1:]:
        raise ValueError(f"predictions [N,K,T,2] and truth [N,T,2] do not match: {pred.shape} vs {truth.shape}")
    return np.linalg.norm(pred - truth[:, None], axis=-1)


@dataclass(frozen=True)
class PerSampleErrors:
    """Per-sample errors. Attributes: min_ade, min_fde (independent), joint_fde (FDE of the argmin-ADE mode): [N]."""

    min_ade: np.ndarray
    min_fde: np.ndarray
    joint_fde: np.ndarray


def per_sample_errors(pred: np.ndarray, truth: np.ndarray) -> PerSampleErrors:
    """min over k of ADE and of FDE, each minimised independently, plus the joint FDE."""
    d = displacement(pred, truth)
    ade = d.mean(axis=2)
    fde = d[:, :, -1]
    best = np.argmin(ade, axis=1)
    return PerSampleErrors(ade.min(axis=1), fde.min(axis=1), fde[np.arange(len(best)), best])


def min_ade(pred: np.ndarray, truth: np.ndarray) -> float:
    """mean_i min_k (1/T) Σ_t ||ŷ_k,t − y_t||."""
    return float(per_sample_errors(pred, truth).min_ade.mean())


def min_fde(pred: np.ndarray, truth: np.ndarray) -> float:
    """mean_i min_k ||ŷ_k,T − y_T|| (minimised over k independently of ADE)."""
    return float(per_sample_errors(pred, truth).min_fde.mean())


@dataclass(frozen=True)
class OpenLoopSummary:
    """Aggregate open-loop accuracy. Attributes: min_ade, min_fde, joint_fde (units of the inputs), samples, k."""

    min_ade: float
    min_fde: float
    joint_fde: float
    samples: int
    k: int

    def as_dict(self) -> dict:
        return asdict(self)


def summarize(pred: np.ndarray, truth: np.ndarray) -> OpenLoopSummary:
    e = per_sample_errors(pred, truth)
    return OpenLoopSummary(float(e.min_ade.mean()), float(e.min_fde.mean()), float(e.joint_fde.mean()), int(len(e.min_ade)), int(pred.shape[1]))


def offroad_fraction(points_px: np.ndarray, onroad: np.ndarray) -> float:
    """Share of points [..., 2] (pixels, x=column, y=row) that fall outside the on-road mask (or the image)."""
    pts = np.asarray(points_px, dtype=float).reshape(-1, 2)
    if pts.size == 0:
        return float("nan")
    col = np.floor(pts[:, 0]).astype(int)
    row = np.floor(pts[:, 1]).astype(int)
    h, w = onroad.shape
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    on = np.zeros(len(pts), dtype=bool)
    on[inside] = onroad[row[inside], col[inside]]
    return float(1.0 - on.mean())
