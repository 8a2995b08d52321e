"""Half-plane agent rows for ``agent_constraint='halfplane'``: a linear row per slot and MPC step that keeps the robot
clear of the agent's segment swept over the step (the convex-feasible-set linearisation around the warm-start plan)."""

from __future__ import annotations

import numpy as np

__all__ = ["swept_halfplanes"]


def swept_halfplanes(agent_xy: np.ndarray, clearance_m: np.ndarray, plan_xy: np.ndarray,
                     robot_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(support [S, N, 2], normals [S, N, 2]) of the halfplane rows ``n · (p − support) ≥ d``, one per slot
    (agent positions [S, N, 2] at the MPC steps, clearance [S]) and step.

    Each row keeps the robot clear of the agent's whole *swept segment* around step k, from half a step
    before to half a step after (an SDD biker moves 1.8 m per 0.3 s step; the samples alone let a stopped
    robot wait on its line). The normal points from the segment's point nearest the warm-start plan
    [N, 2] towards the plan (the convex-feasible-set linearisation, continuous as the plan moves); the
    support is the segment's end furthest along it, so the half-plane clears the whole segment. A slot whose
    disc holds the robot now (at step 1) would, through a plan that runs on past the agent, put the robot
    on its far side; its normals point towards the robot's current position instead (leave the way it
    came), as where the plan touches the segment; +x where the robot does too."""
    a = np.asarray(agent_xy, float)
    ahead = np.concatenate([a[:, 1:], 2 * a[:, -1:] - a[:, -2:-1]], axis=1) if a.shape[1] > 1 else a
    behind = np.concatenate([2 * a[:, :1] - a[:, 1:2], a[:, :-1]], axis=1) if a.shape[1] > 1 else a
    start, end = (a + behind) / 2, (a + ahead) / 2  # the segment from half a step before to half after
    seg = end - start
    along = np.einsum("snd,snd->sn", plan_xy[None] - start, seg) / np.maximum(np.einsum("snd,snd->sn", seg, seg), 1e-12)
    nearest = start + np.clip(along, 0.0, 1.0)[..., None] * seg
    to_plan = plan_xy[None] - nearest
    to_robot = np.broadcast_to(robot_xy[None, None], a.shape) - nearest
    robot_inside = np.linalg.norm(robot_xy[None] - a[:, 0], axis=-1) < np.asarray(clearance_m)  # [S]
    use_robot = robot_inside[:, None, None] | (np.linalg.norm(to_plan, axis=-1, keepdims=True) <= 1e-6)
    normals = np.where(use_robot, to_robot, to_plan)
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    normals = np.where(norm > 1e-6, normals / np.maximum(norm, 1e-12), np.array([1.0, 0.0]))
    start_further = np.einsum("snd,snd->sn", start - end, normals)[..., None] >= 0
    return np.where(start_further, start, end), normals
