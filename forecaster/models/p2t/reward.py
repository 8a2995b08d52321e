"""Reward model (same two-branch structure as the goal model) and the max-ent deep IRL loss.

The scene FCN and the motion GRU give the scene-based and motion-based reward maps; the
path reward is ``r = logsigmoid(scene + motion)`` (<= 0, so every step costs and soft value
iteration is well posed). Training follows Wulfmeier et al.: the gradient on the reward map
is ``E_pi[svf] - svf_expert``, with the soft-optimal policy conditioned on the true goal.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from forecaster.models.p2t.encoders import SceneMotionModel
from forecaster.models.p2t.mdp import VI_STEPS, expert_visitation, path_log_likelihood, soft_value_iteration, visitation_frequencies


class RewardModel(SceneMotionModel):
    """Path-state rewards [B, size, size] (<= 0) from crops and histories."""

    def forward(self, crops: torch.Tensor, hist: torch.Tensor) -> torch.Tensor:
        return self.combine(self.scene(crops)[:, 0], hist)

    def combine(self, scene_map: torch.Tensor, hist: torch.Tensor) -> torch.Tensor:
        """The path reward from the scene branch's map [B, size, size] and the histories (the one formula)."""
        return F.logsigmoid(scene_map + self.motion(hist))


def irl_loss(reward: torch.Tensor, paths: torch.Tensor, goal: torch.Tensor, start: int,
             prior_weight: float = 0.0, prior_reward: float = -4.0) -> tuple[torch.Tensor, dict]:
    """Surrogate loss whose gradient w.r.t. ``reward`` is (expected svf - expert svf) / B
    (+ ``prior_weight * 2 (reward - prior_reward) / B`` with the prior).

    ``paths``: expert flat-cell paths [B, L] (-1 padded) from ``start``; ``goal``: their last cell [B].
    Also returns the (non-differentiable) mean expert-path log-likelihood under the policy.

    Why the prior (issue 14): cells that neither the policy nor the expert visits get no IRL gradient,
    and the visited ones are mostly walkway (the agent stands on one), where the policy's extra
    visitation pushes the reward *down*; left alone, the scene branch learned walkway = costly,
    grass = free (negative correlation with the walkable map on val). A weak L2 pull of every
    cell towards a low reward makes "no evidence" mean "costly", so walkways that experts use stand out.
    """
    b, h, w = reward.shape
    policy = soft_value_iteration(reward, goal)
    svf, _ = visitation_frequencies(policy, torch.full((b,), start, dtype=torch.long), horizon=VI_STEPS)
    expert = expert_visitation(paths, h, w)
    loss = (reward * (svf - expert)).sum() / b
    if prior_weight:
        loss = loss + prior_weight * ((reward - prior_reward) ** 2).sum() / b
    ll = path_log_likelihood(policy, paths)
    return loss, {"expert_ll": float(ll.mean()), "svf_l1": float((svf - expert).abs().sum((1, 2)).mean())}


def path_goals(paths: torch.Tensor) -> torch.Tensor:
    """Last cell [B] of each -1 padded path [B, L]."""
    n = (paths >= 0).sum(1).clamp(min=1)
    return paths.gather(1, (n - 1)[:, None])[:, 0]
