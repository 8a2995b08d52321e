"""Passive-safety filter: never send a command after which the robot could no longer brake clear.

Fraichard's passive safety: a robot is safe if, whatever it does next, it can still come to rest
before any collision; a contact it suffers at rest is the other party's. The filter checks the
controller's command against the forecast modes whose probability is at least ``probability_floor``
(and, for observed agents without a forecast, their current position held):

1. roll the robot out (``testbed.control.rollout``, the world's model) over ``horizon_s``: the
   command for one step, then braking at the limit with the command's turn rate held;
2. if that roll-out is at fault with any such mode at any step (discs, with a margin, overlapping
   while the robot moves towards the partner faster than 0.1 m/s), try the evasive manoeuvres of
   the contact forensics (brake / hold speed / full speed × turn rates), braking ones first, and send
   the first that stays clear; if none does, brake with the command's turn rate (the least speed at
   any contact).

The same rule, run from the record, is how ``testbed.runs.forensics`` decides that a contact was
avoidable; this filter is what makes a controller respect it with its forecast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.control.base import ControlObservation, Forecast
from testbed.control.rollout import at_fault_onsets, rollout
from testbed.scenario.spec import RobotLimits

__all__ = ["SafetyFilter", "evasive_manoeuvres"]


def evasive_manoeuvres(limits: RobotLimits, v0: float) -> list[tuple[str, float, float]]:
    """(name, commanded v, commanded ω) held constant: brake / hold / full speed × ω ∈ {0, ±ω_max/2, ±ω_max}."""
    speeds = {"brake": max(limits.v_min_mps, 0.0), "hold": v0, "full": limits.v_max_mps}
    return [(f"{s}/turn{f:+.1f}", speeds[s], f * limits.omega_max_radps)
            for s in ("brake", "hold", "full") for f in (0.0, 0.5, -0.5, 1.0, -1.0)]


@dataclass(frozen=True)
class SafetyFilter:
    """Attributes: probability_floor (modes below it are ignored), horizon_s (roll-out length),
    margin_m (added to the disc radii), enabled.

    Each agent's reach also grows by its speed × ``forecast.dt_s / 4`` (at most ``max_speed_margin_m``):
    forecasts are 0.4 s samples, interpolated linearly, and an agent that jitters or swerves between
    two samples (the nexus_5 cars' annotations jump 0.3-0.7 m per 0.1 s) is elsewhere in between.
    The speed is the larger of the observed one and the fastest step of its modes."""

    probability_floor: float = 0.1
    horizon_s: float = 2.0
    margin_m: float = 0.05
    max_speed_margin_m: float = 0.3
    enabled: bool = True

    def partners(self, observation: ControlObservation, forecast: Forecast, dt_s: float,
                 robot_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions [P, T+1, 2] on the filter's grid (t = 0, dt, ..., horizon) and reaches [P]."""
        steps = int(round(self.horizon_s / dt_s))
        t = dt_s * np.arange(steps + 1)
        pos, reach = [], []
        valid = np.asarray(forecast.valid, bool)
        if valid.any():
            future = forecast.positions_at(t)[valid]  # [M, K, T+1, 2]
            prob = np.asarray(forecast.probabilities, float)[valid]
            keep = (prob >= self.probability_floor) | (prob >= prob.max(axis=1, keepdims=True))
            speed = np.linalg.norm(np.diff(forecast.trajectories[valid], axis=2), axis=-1).max(axis=(1, 2)) / forecast.dt_s
            vel = np.asarray(observation.agent_velocities, float).reshape(-1, 2)
            rows = np.flatnonzero(valid)
            seen = rows < len(vel)
            speed[seen] = np.fmax(speed[seen], np.linalg.norm(np.nan_to_num(vel[rows[seen]]), axis=1))
            grow = np.minimum(self.max_speed_margin_m, speed * forecast.dt_s / 4)
            r = np.asarray(forecast.radius_m, float)[valid] + grow
            pos.append(future[keep])
            reach.append(np.repeat(r[:, None], prob.shape[1], axis=1)[keep])
        obs = np.asarray(observation.agent_positions, float).reshape(-1, 2)
        ids = observation.agent_ids
        has_fc = np.zeros(len(obs), bool)
        has_fc[: min(len(valid), len(obs))] = valid[: len(obs)]
        alone = np.isfinite(obs).all(axis=1) & ~has_fc
        if alone.any():
            pos.append(np.repeat(obs[alone][:, None], steps + 1, axis=1))
            reach.append(np.asarray(observation.agent_radius_m, float)[alone])
        if not pos:
            return np.zeros((0, steps + 1, 2)), np.zeros(0)
        return np.concatenate(pos), np.concatenate(reach) + robot_radius_m + self.margin_m

    def filter(self, command: tuple[float, float], observation: ControlObservation, forecast: Forecast,
               limits: RobotLimits, dt_s: float) -> tuple[tuple[float, float], str]:
        """The command to send and '' (unchanged) or the name of the manoeuvre that replaced it."""
        if not self.enabled:
            return command, ""
        partners, reach = self.partners(observation, forecast, dt_s, limits.radius_m)
        if len(partners) == 0:
            return command, ""
        robot = np.asarray(observation.robot, float)
        steps = partners.shape[1] - 1
        v, w = float(command[0]), float(command[1])
        moves = [("command", v, w)] + [(f"brake/turn={w:+.2f}", limits.v_min_mps, w)] + evasive_manoeuvres(limits, float(robot[3]))
        v_cmd = np.array([[mv] + [limits.v_min_mps if i == 0 else mv] * (steps - 1) for i, (_, mv, _) in enumerate(moves)])
        w_cmd = np.array([[mw] * steps for _, _, mw in moves])
        def at_fault(v_seq: np.ndarray, w_seq: np.ndarray) -> np.ndarray:  # the present (step 0) cannot be changed
            paths = rollout(robot, v_seq, w_seq, limits, dt_s)[:, 1:]
            return at_fault_onsets(paths, partners[:, 1:], reach, dt_s, while_overlapping=True)

        if not at_fault(v_cmd[:1], w_cmd[:1])[0]:
            return command, ""
        hit = at_fault(v_cmd[1:], w_cmd[1:])
        for (name, mv, mw), h in zip(moves[1:], hit):
            if not h:
                return (mv, mw), name
        return (limits.v_min_mps, w), f"brake/turn={w:+.2f} (none clear)"
