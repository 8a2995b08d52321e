"""Part 1 -> part 2 glue: per-cell scene features and sampled grid plans for a batch of agents.

:class:`PlannerModels` holds the goal and reward models (from their weight files, or from the
snapshot embedded in ``p2t_generator.pt`` so a generator always runs with the planner it was
trained on). :meth:`PlannerModels.plan` samples goals from the goal heatmap, solves the
goal-conditioned MDP on the learned reward (batched soft value iteration) and rolls the policies
out, exactly as :class:`forecaster.models.p2t.planner.GridPlanner` does, but in chunks of agents
and without the world-pixel conversion (the generator works in the agent frame).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import torch

from forecaster.models.p2t.dataset import GridData
from forecaster.models.p2t.generator import MAX_WAYPOINTS, cell_feature_maps
from forecaster.models.p2t.goal import sample_goals
from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.mdp import Policy, rollout, soft_value_iteration
from forecaster.models.p2t.train import default_weights, model_from_checkpoint


def file_sha1(path: str | Path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:12]


def _model_from_ckpt(ck: dict, where: str):
    return model_from_checkpoint(ck, where)


@dataclass
class Plans:
    """Attributes: feats float [B, F, size, size] per-cell scene features; paths long [B, M, L]
    sampled flat-cell paths from the centre (-1 after the end); goals long [B, M] their goal cells."""

    feats: torch.Tensor
    paths: torch.Tensor
    goals: torch.Tensor


class PlannerModels:
    """Goal model + reward model of part 1."""

    def __init__(self, goal_ckpt: dict, reward_ckpt: dict, source: dict | None = None):
        self.goal_ckpt, self.reward_ckpt = goal_ckpt, reward_ckpt
        self.goal_model = _model_from_ckpt(goal_ckpt, source.get("goal", "goal") if source else "goal")
        self.reward_model = _model_from_ckpt(reward_ckpt, source.get("reward", "reward") if source else "reward")
        if self.goal_model.grid != self.reward_model.grid:
            raise ValueError(f"goal and reward models use different grids: {self.goal_model.grid} vs {self.reward_model.grid}")
        self.grid: GridSpec = self.goal_model.grid
        self.source = source or {}

    @staticmethod
    def from_files(goal: str | Path | None = None, reward: str | Path | None = None) -> "PlannerModels":
        goal, reward = Path(goal or default_weights("goal")), Path(reward or default_weights("reward"))
        cks = [torch.load(p, map_location="cpu", weights_only=False) for p in (goal, reward)]
        return PlannerModels(*cks, source={"goal": str(goal), "reward": str(reward),
                                           "goal_sha1": file_sha1(goal), "reward_sha1": file_sha1(reward)})

    def snapshot(self) -> dict:
        """What ``p2t_generator.pt`` embeds: both checkpoints (weights + configs) and where they came from."""
        keep = ("kind", "config", "state_dict", "best")
        return {"goal": {k: self.goal_ckpt[k] for k in keep if k in self.goal_ckpt},
                "reward": {k: self.reward_ckpt[k] for k in keep if k in self.reward_ckpt}, "source": self.source}

    @staticmethod
    def from_snapshot(snap: dict, where: str) -> "PlannerModels":
        return PlannerModels(snap["goal"], snap["reward"], source={**snap.get("source", {}), "goal": f"{where}[goal]",
                                                                   "reward": f"{where}[reward]"})

    @torch.no_grad()
    def features(self, crops: torch.Tensor, hist: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(cell features [B, F, s, s], goal log-probabilities [B, s*s], reward [B, s, s])."""
        logp = self.goal_model(crops, hist)
        reward = self.reward_model(crops, hist)
        return cell_feature_maps(crops, reward, logp, self.grid.crop_per_cell), logp, reward

    @torch.no_grad()
    def plan(self, gd: GridData, goals: int, rollouts: int, generator: torch.Generator, chunk: int = 128,
             max_len: int = MAX_WAYPOINTS) -> Plans:
        """``goals`` sampled goals x ``rollouts`` roll-outs per agent (M = goals * rollouts paths)."""
        feats, paths, gl = [], [], []
        size = self.grid.size
        for s in range(0, len(gd), chunk):
            crops = torch.from_numpy(gd.crops[s:s + chunk])
            hist = torch.from_numpy(gd.hist[s:s + chunk])
            b = len(crops)
            f, logp, reward = self.features(crops, hist)
            g = sample_goals(logp, goals, generator)
            # goals are sampled with replacement: solve the MDP once per distinct (agent, goal) pair
            pair = (torch.arange(b)[:, None] * size * size + g).reshape(-1)
            uniq, inv = torch.unique(pair, return_inverse=True)
            pol = soft_value_iteration(reward[uniq // (size * size)], uniq % (size * size))
            policy = Policy(pol.log_pi[inv], pol.value[inv], pol.goal[inv])
            start = torch.full((b * goals,), self.grid.centre_index, dtype=torch.long)
            p = rollout(policy, start, rollouts, max_len, generator).view(b, goals * rollouts, max_len)
            feats.append(f)
            paths.append(p)
            gl.append(g.repeat_interleave(rollouts, 1))
        if not feats:
            z = torch.zeros((0, goals * rollouts), dtype=torch.long)
            return Plans(torch.zeros((0, 12, size, size)), torch.zeros((0, goals * rollouts, max_len), dtype=torch.long), z)
        return Plans(torch.cat(feats), torch.cat(paths), torch.cat(gl))

