"""Vectorised robot roll-outs and the at-fault contact test, shared by the safety filter, the sampling
MPC and the contact forensics (``testbed.runs.forensics``).

``rollout`` is ``testbed.world.robot.clip_command`` followed by ``step_unicycle`` (the world's exact
arc integration), applied to C candidate command sequences at once with numpy;
tests/testbed/test_rollout.py checks it against those two functions step by step.
``at_fault_onsets`` applies the world's contact rule (``testbed.world.contacts``): discs overlapping
at a step end, at fault when the robot is faster than 0.1 m/s with a velocity component towards the
partner at the onset.
"""

from __future__ import annotations

import numpy as np

from testbed.scenario.spec import RobotLimits
from testbed.world.contacts import AT_FAULT_SPEED_MPS

__all__ = ["at_fault_onsets", "rollout"]


def rollout(start: np.ndarray, v_cmd: np.ndarray, w_cmd: np.ndarray, limits: RobotLimits, dt_s: float) -> np.ndarray:
    """States [C, T+1, 5] (x, y, θ, v, ω) of C command sequences v_cmd, w_cmd [C, T] from ``start`` [5]."""
    v_cmd, w_cmd = np.broadcast_arrays(np.atleast_2d(np.asarray(v_cmd, float)), np.atleast_2d(np.asarray(w_cmd, float)))
    v_cmd, w_cmd = np.nan_to_num(v_cmd, nan=0.0), np.nan_to_num(w_cmd, nan=0.0)  # clip_command: non-finite -> 0
    c, t = v_cmd.shape
    out = np.empty((c, t + 1, 5))
    out[:, 0] = np.asarray(start, float)[None, :5]
    x, y, th, v, w = (out[:, 0, i].copy() for i in range(5))
    dv, dw = limits.accel_max_mps2 * dt_s, limits.alpha_max_radps2 * dt_s
    for k in range(t):
        v_lo, v_hi = np.maximum(limits.v_min_mps, v - dv), np.minimum(limits.v_max_mps, v + dv)
        w_lo, w_hi = np.maximum(-limits.omega_max_radps, w - dw), np.minimum(limits.omega_max_radps, w + dw)
        vk, wk = v_cmd[:, k], w_cmd[:, k]
        v = np.clip(vk, np.minimum(v_lo, v_hi), np.maximum(v_lo, v_hi))
        w = np.clip(wk, np.minimum(w_lo, w_hi), np.maximum(w_lo, w_hi))
        straight = np.abs(w) < 1e-6
        w_safe = np.where(straight, 1.0, w)
        arc_x = v / w_safe * (np.sin(th + w * dt_s) - np.sin(th))
        arc_y = -v / w_safe * (np.cos(th + w * dt_s) - np.cos(th))
        x = x + np.where(straight, v * dt_s * np.cos(th), arc_x)
        y = y + np.where(straight, v * dt_s * np.sin(th), arc_y)
        th = np.arctan2(np.sin(th + w * dt_s), np.cos(th + w * dt_s))
        out[:, k + 1] = np.stack([x, y, th, v, w], axis=1)
    return out


def at_fault_onsets(paths: np.ndarray, partners: np.ndarray, reach_m: np.ndarray, dt_s: float,
                    while_overlapping: bool = False, any_direction: np.ndarray | None = None,
                    start: np.ndarray | None = None, towards_margin_rad: float = 0.0) -> np.ndarray:
    """bool [C]: whether robot path c [C, T+1, 5] has an at-fault contact onset with any partner
    [P, T+1, 2] (NaN = unknown at that step; reach_m [P] or [P, T+1] = robot + partner radius, per step where
    it grows, as for the safety filter's agents of unknown velocity). An overlap already
    present at step 0 is an onset there (the forensics' view: the partner appeared on the robot).

    ``while_overlapping``: stricter, for the safety filter: every step inside the reach counts, not only
    the onsets, so the robot may not keep moving towards an agent it is already (nearly) touching.
    ``any_direction`` (bool [P]): partners whose motion is unknown (the safety filter's stand-ins for a
    just-seen agent); any overlap while the robot moves counts, whichever way it moves.
    ``start`` (state [5]): where the robot was one step before ``paths[:, 0]`` (the safety filter's
    present). Given, step 0's velocity is its displacement from there, as the world takes it at every
    onset (``testbed.world.physics``); without it, step 0 has no step behind it and its velocity is
    v along the heading.
    ``towards_margin_rad``: stricter, for the safety filter: "towards" from this angle past square, i.e. the
    velocity within 90° + margin of the partner's direction. 0 is the world's rule (a positive component);
    a margin keeps the filter off the 90° knife-edge, where an error of a few centimetres in a forecast
    partner's position flips the sign of the component."""
    partners = np.asarray(partners, float)
    if partners.size == 0:
        return np.zeros(len(paths), bool)
    rel = partners[None] - paths[:, None, :, :2]  # [C, P, T+1, 2]
    d = np.linalg.norm(rel, axis=-1)
    reach = np.asarray(reach_m, float)
    overlap = np.isfinite(d) & (d < (reach[None, :, None] if reach.ndim == 1 else reach[None]))
    overlap_before = np.concatenate([np.zeros(overlap.shape[:2] + (1,), bool), overlap[..., :-1]], axis=-1)
    onset = overlap if while_overlapping else overlap & ~overlap_before
    vel = np.empty(paths.shape[:2] + (2,))
    vel[:, 1:] = np.diff(paths[:, :, :2], axis=1) / dt_s
    if start is None:
        vel[:, 0] = paths[:, 0, 3:4] * np.stack([np.cos(paths[:, 0, 2]), np.sin(paths[:, 0, 2])], axis=1)
    else:
        vel[:, 0] = (paths[:, 0, :2] - np.asarray(start, float)[:2]) / dt_s
    rel = np.nan_to_num(rel)
    component = np.einsum("ctd,cptd->cpt", vel, rel)  # v · (partner − robot)
    if towards_margin_rad > 0:  # cos(angle) > −sin(margin)
        component += np.sin(towards_margin_rad) * np.linalg.norm(vel, axis=-1)[:, None] * np.linalg.norm(rel, axis=-1)
    towards = component > 0
    if any_direction is not None:
        towards |= np.asarray(any_direction, bool)[None, :, None]
    moving = (np.abs(paths[:, :, 3]) > AT_FAULT_SPEED_MPS)[:, None, :]
    return (onset & towards & moving).any(axis=(1, 2))
