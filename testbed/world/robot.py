"""Unicycle robot: state (x, y, θ), commands (v, ω), limits that clip and count."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.scenario.spec import RobotLimits

__all__ = ["RobotLimits", "RobotState", "clip_command", "step_unicycle"]


@dataclass(frozen=True)
class RobotState:
    """Pose and current velocity command. Attributes: x_m, y_m, theta_rad, v_mps, omega_radps."""

    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float = 0.0
    omega_radps: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def as_array(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.theta_rad, self.v_mps, self.omega_radps])


def clip_command(limits: RobotLimits, state: RobotState, v: float, omega: float, dt_s: float) -> tuple[float, float, bool]:
    """Apply speed, turn-rate and acceleration limits; return (v, ω, was_clipped)."""
    v_lo = max(limits.v_min_mps, state.v_mps - limits.accel_max_mps2 * dt_s)
    v_hi = min(limits.v_max_mps, state.v_mps + limits.accel_max_mps2 * dt_s)
    w_lo = max(-limits.omega_max_radps, state.omega_radps - limits.alpha_max_radps2 * dt_s)
    w_hi = min(limits.omega_max_radps, state.omega_radps + limits.alpha_max_radps2 * dt_s)
    if not (np.isfinite(v) and np.isfinite(omega)):
        v, omega = 0.0, 0.0
    vc = float(np.clip(v, min(v_lo, v_hi), max(v_lo, v_hi)))
    wc = float(np.clip(omega, min(w_lo, w_hi), max(w_lo, w_hi)))
    clipped = abs(vc - v) > 1e-9 or abs(wc - omega) > 1e-9
    return vc, wc, clipped


def step_unicycle(state: RobotState, v: float, omega: float, dt_s: float) -> RobotState:
    """Exact unicycle integration over dt_s for constant (v, ω) (arc when ω ≠ 0)."""
    th = state.theta_rad
    if abs(omega) < 1e-6:
        x = state.x_m + v * dt_s * np.cos(th)
        y = state.y_m + v * dt_s * np.sin(th)
    else:
        x = state.x_m + v / omega * (np.sin(th + omega * dt_s) - np.sin(th))
        y = state.y_m - v / omega * (np.cos(th + omega * dt_s) - np.cos(th))
    th_new = float(np.arctan2(np.sin(th + omega * dt_s), np.cos(th + omega * dt_s)))
    return RobotState(float(x), float(y), th_new, float(v), float(omega))
