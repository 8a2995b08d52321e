"""Inference of part 1: sample goals from the goal model, solve the goal-conditioned MDP on the
learned reward, roll out the policies to grid paths. Part 2 (the trajectory generator) plugs on
top of :meth:`GridPlanner.plan`, whose :class:`PlanResult` gives way-points per sampled goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from forecaster.models.p2t.dataset import GridData
from forecaster.models.p2t.goal import sample_goals
from forecaster.models.p2t.grid import cells_to_world
from forecaster.models.p2t.mdp import VI_STEPS, Policy, rollout, soft_value_iteration, visitation_frequencies
from forecaster.models.p2t.train import default_weights, load_model


@dataclass
class PlanResult:
    """Plans of B agents for G sampled goals, R roll-outs each.

    Attributes:
        goal_logp: float [B, size*size] goal-model log-probabilities.
        goals: long [B, G] sampled flat goal cells.
        reward: float [B, size, size] learned path reward (<= 0).
        svf: float [B, size, size] expected visitation frequencies, averaged over the G goals (zeros unless ``with_svf``).
        paths: long [B, G, R, L] flat-cell roll-outs from the centre cell, -1 after the end.
        paths_px: float [B, G, R, L, 2] cell centres of ``paths`` in world pixels (NaN padding).
    """

    goal_logp: torch.Tensor
    goals: torch.Tensor
    reward: torch.Tensor
    svf: torch.Tensor
    paths: torch.Tensor
    paths_px: np.ndarray


class GridPlanner:
    """Goal model + reward model + soft value iteration (batched over agents x goals)."""

    def __init__(self, goal_weights: str | Path | None = None, reward_weights: str | Path | None = None):
        self.goal_model, self.goal_ckpt = load_model(goal_weights or default_weights("goal"))
        self.reward_model, self.reward_ckpt = load_model(reward_weights or default_weights("reward"))
        if self.goal_model.grid != self.reward_model.grid:
            raise ValueError(f"goal and reward models use different grids: {self.goal_model.grid} vs {self.reward_model.grid}")
        self.grid = self.goal_model.grid

    @torch.no_grad()
    def plan(self, gd: GridData, goals: int = 20, rollouts: int = 1, seed: int = 0, with_svf: bool = False,
             max_len: int = VI_STEPS) -> PlanResult:
        gen = torch.Generator().manual_seed(seed)
        crops, hist = torch.from_numpy(gd.crops), torch.from_numpy(gd.hist)
        logp = self.goal_model(crops, hist)
        g = sample_goals(logp, goals, gen)
        reward = self.reward_model(crops, hist)
        b, size = len(gd), self.grid.size
        policy = soft_value_iteration(reward.repeat_interleave(goals, 0), g.reshape(-1))
        start = torch.full((b * goals,), self.grid.centre_index, dtype=torch.long)
        svf = torch.zeros_like(reward)
        if with_svf:
            svf = visitation_frequencies(policy, start)[0].view(b, goals, size, size).mean(1)
        paths = rollout(policy, start, rollouts, max_len, gen).view(b, goals, rollouts, max_len)
        px = cells_to_world(paths.numpy().reshape(b, -1), size, gd.cell_px, gd.origin_px, gd.heading)
        return PlanResult(logp, g, reward, svf, paths, px.reshape(b, goals, rollouts, max_len, 2))


def uniform_policy(b: int, size: int, goal: torch.Tensor, value: float) -> Policy:
    """Goal-conditioned soft-optimal policy for a constant path reward ``value`` (the planner baseline)."""
    return soft_value_iteration(torch.full((b, size, size), float(value)), goal)
