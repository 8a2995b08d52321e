"""Goal prediction: scene FCN heatmap + motion GRU polar map, added, softmax over grid cells.

Also the constant-velocity heuristic heatmap it is compared with: a Gaussian (width fitted on
validation) around the CV extrapolation of the history to the end of the horizon.
"""

from __future__ import annotations

import numpy as np
import torch

from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from forecaster.models.baselines import fit_velocity
from forecaster.models.p2t.encoders import SceneMotionModel
from forecaster.models.p2t.grid import GridSpec, cell_centres_local


class GoalModel(SceneMotionModel):
    """log goal probabilities [B, size*size] from crops [B, 6, S, S] and histories [B, 8, 2] (cells)."""

    def forward(self, crops: torch.Tensor, hist: torch.Tensor) -> torch.Tensor:
        s, m = self.branches(crops, hist)
        return torch.log_softmax((s + m).flatten(1), dim=1)


def goal_nll(log_prob: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Per-agent negative log-likelihood [B] of the true goal cells [B]."""
    return -log_prob.gather(1, goal[:, None])[:, 0]


def sample_goals(log_prob: torch.Tensor, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """k goal cells per agent [B, k], sampled with replacement from the heatmap."""
    return torch.multinomial(log_prob.exp(), k, replacement=True, generator=generator)


def best_of_k_distance(goals: np.ndarray, true_local: np.ndarray, size: int, cell_px: np.ndarray) -> np.ndarray:
    """min_k distance [B] in pixels between sampled goal cell centres [B, k] and the true goal [B, 2] (cells)."""
    xy = cell_centres_local(size)[goals]  # [B, k, 2] cells
    d = np.linalg.norm(xy - true_local[:, None], axis=-1) * np.asarray(cell_px)[:, None]
    return d.min(axis=1)


def cv_endpoint_cells(hist_cells: np.ndarray) -> np.ndarray:
    """CV extrapolation [B, 2] of agent-frame histories (cells) to the end of the horizon."""
    v = fit_velocity(np.asarray(hist_cells, float) * 1.0, fit_steps=4)  # cells per second
    return hist_cells[:, -1] + v * FORECAST_DT_S * HORIZON_STEPS


def cv_heatmap(hist_cells: np.ndarray, grid: GridSpec, sigma_cells: float) -> np.ndarray:
    """log probabilities [B, size*size] of an isotropic Gaussian (sigma in cells) around the CV endpoint."""
    mu = cv_endpoint_cells(hist_cells)
    xy = cell_centres_local(grid.size)
    d2 = ((xy[None] - mu[:, None]) ** 2).sum(-1)
    logits = -0.5 * d2 / sigma_cells ** 2
    return logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)
