"""Passive-safety filter: never send a command after which the robot could no longer brake clear.

Fraichard's passive safety: a robot is safe if, whatever it does next, it can still come to rest
before any collision; a contact it suffers at rest is the other party's. The filter checks the
controller's command against the forecast modes whose probability is at least ``probability_floor``
(0: every mode) and against the observed agents that have no forecast yet (an agent that appeared since the last
forecast): at their observed velocity, or, while their velocity is not yet known (``unknown_for_s`` after
they appear: the forecast period by default), anywhere within the disc it could reach at ``unknown_speed_mps``
(a reach growing by ``unknown_speed_mps`` × t: until session 16 it was 8 headings, and the robot could drive
between two of them, tests/testbed/test_controllers_safety.py):

1. roll the robot out (``testbed.control.rollout``, the world's model) over ``horizon_s``: the
   command for one step, then braking at the limit with the command's turn rate held;
2. if that roll-out is at fault with any such mode at any step (discs, with a margin, overlapping
   while the robot moves towards the partner faster than 0.1 m/s; "towards" from ``towards_margin_deg``
   past square, since a forecast partner's bearing is a few degrees off), try the evasive manoeuvres of
   the contact forensics (brake / hold speed / full speed × turn rates), braking ones first, and send
   the first that stays clear; if none does, brake with the command's turn rate (the least speed at
   any contact).

The same rule, run from the record, is how ``testbed.runs.forensics`` decides that a contact was
avoidable; this filter is what makes a controller respect it with its forecast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from forecaster.constants import FORECAST_DT_S
from testbed.control.base import ControlObservation, Forecast
from testbed.control.rollout import at_fault_onsets, rollout
from testbed.scenario.spec import RobotLimits

__all__ = ["AgentTracker", "SafetyFilter", "evasive_manoeuvres"]

def evasive_manoeuvres(limits: RobotLimits, v0: float) -> list[tuple[str, float, float]]:
    """(name, commanded v, commanded ω) held constant: brake / hold / full speed × ω ∈ {0, ±ω_max/2, ±ω_max}."""
    speeds = {"brake": max(limits.v_min_mps, 0.0), "hold": v0, "full": limits.v_max_mps}
    return [(f"{s}/turn{f:+.1f}", speeds[s], f * limits.omega_max_radps)
            for s in ("brake", "hold", "full") for f in (0.0, 0.5, -0.5, 1.0, -1.0)]


class AgentTracker:
    """What a controller learns from the observations themselves (0.1 s apart), per agent id.

    * **First sight.** In the step an agent appears the world cannot give its velocity (there is no
      previous position; it reports 0), and a biker appearing 3 m away at 4.5 m/s can only be avoided by
      braking in that very step (quad_0 in the 1000-episode headline). Agents present at the episode's
      first step count as known: their velocity comes from the logged history. An agent stays "first
      sight" (velocity unknown) for ``unknown_for_s`` after it appears: by default the forecast period
      (0.4 s), so until a forecast can hold it, since one 0.1 s difference of a wobbling SDD box is no
      velocity. Until session 11 it was the first step only (0.1 s); with the oracle on the non-test videos
      that left 4 avoidable contacts where the robot drove on for one step (docs/history/issue13.md, session 11).
    * **Jitter.** The largest second difference |p(k) − 2 p(k−1) + p(k−2)| of the agent's observed
      positions over the last ``window_s``. SDD's hand-drawn boxes wobble: over 2 s this is ~0.2 m
      for the median walker or biker (0.1 s steps), and up to 0.7 m (p90) / 1.4 m (p99) for nexus_5's car boxes, which jump
      towards the robot and back between two 0.4 s forecast samples. No forecast at 0.4 s can show such
      a jump, so the safety filter keeps more distance from the agent, for the jitter above its deadband
      (``SafetyFilter.jitter_deadband_m``). It says how noisy the agent's track is, not where it goes, so
      it does not lend a forecaster the observed velocity."""

    def __init__(self, window_s: float = 2.0, unknown_for_s: float = FORECAST_DT_S) -> None:
        self.window_s = window_s
        self.unknown_for_s = unknown_for_s
        self.reset()

    def reset(self) -> None:
        self._started = False
        self._new_since: dict[int, float] = {}  # id -> time it appeared (agents that appeared after the start)
        self._track: dict[int, tuple[float, np.ndarray, np.ndarray | None]] = {}  # id -> (t, p(k-1), p(k-2))
        self._jumps: dict[int, list[tuple[float, float]]] = {}  # id -> [(t, second difference m)]

    def update(self, observation: ControlObservation, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(first_sight bool [M], jitter_m float [M]) for the observation's slots; call once per step."""
        pos = np.asarray(observation.agent_positions, float).reshape(-1, 2)
        first, jitter = np.zeros(len(pos), bool), np.zeros(len(pos))
        if observation.agent_ids is None:
            return first, jitter
        now = float(observation.time_s)
        for i, a in enumerate(np.asarray(observation.agent_ids, int).tolist()):
            if a < 0 or not np.isfinite(pos[i]).all():
                continue
            last = self._track.get(a)
            if self._started and last is None:  # never seen before (a track is kept for the whole episode)
                self._new_since[a] = now
            first[i] = a in self._new_since and now - self._new_since[a] < self.unknown_for_s - 0.5 * dt_s
            consecutive = last is not None and abs(now - last[0] - dt_s) < 0.5 * dt_s
            jumps = [j for j in self._jumps.get(a, []) if j[0] > now - self.window_s]
            if consecutive and last[2] is not None:
                jumps.append((now, float(np.linalg.norm(pos[i] - 2 * last[1] + last[2]))))
            self._jumps[a] = jumps
            jitter[i] = max((d for _, d in jumps), default=0.0)
            self._track[a] = (now, pos[i].copy(), last[1] if consecutive else None)
        self._started = True
        return first, jitter


@dataclass(frozen=True)
class SafetyFilter:
    """Attributes: probability_floor (modes below it are ignored; each agent's most likely mode never is),
    horizon_s (roll-out length), margin_m (added to the disc radii), unknown_for_s (how long after it appears an
    agent's velocity counts as unknown: the controller's ``AgentTracker`` rule), towards_margin_deg (the robot
    counts as moving towards a partner while its velocity is within 90° + this of the partner's direction; the
    world's rule is 90°), enabled.

    ``probability_floor`` is 0 by default: every forecast mode is checked. A floor treats forecasters
    unequally: ``cv-noise``'s 20 equal modes are all "the most likely" and were all checked at 0.1,
    but only ~3 of ``p2t``'s peaked k-means modes (46 % of its mass on val). Checking every mode
    halved ``p2t``'s at-fault rate on the non-test videos (0.200 → 0.100 over 110 crossings, 11 / 0
    discordant) and raised its success (0.709 → 0.809). Uniform and single-mode forecasters are
    unchanged (docs/p2t_classes/README.md).

    Each agent's reach also grows by its speed × ``forecast.dt_s / 4`` (at most ``max_speed_margin_m``):
    forecasts are 0.4 s samples, interpolated linearly, and an agent that jitters or swerves between
    two samples (the nexus_5 cars' annotations jump 0.3-0.7 m per 0.1 s) is elsewhere in between.
    The speed is the larger of the observed one and the fastest step of its modes.

    An observed agent without a forecast moves at its observed velocity (reach grown the same way); in the
    ``unknown_for_s`` after it first appears (``first_sight``, the tracker's rule) it may move at ``unknown_speed_mps``
    in any direction (8 headings): the filter then lets the robot go on only if it could still brake clear of such an
    agent. Each agent's reach also grows by its observed ``jitter`` (``AgentTracker``) above ``jitter_deadband_m``, at most
    ``max_jitter_margin_m``. The deadband (0.3 m, between the p90 wobble of SDD's walker (0.26 m) and biker (0.38 m) boxes over 2 s
    on the non-test videos) keeps the margin for the agents that jump, such as nexus_5's car boxes; without it
    every agent was widened by its wobble, which hid part of a poor forecast (``static``'s at-fault rate fell
    from 0.90 to 0.68 on the headline crossings)."""

    probability_floor: float = 0.0
    horizon_s: float = 2.0
    margin_m: float = 0.05
    max_speed_margin_m: float = 0.3
    unknown_speed_mps: float = 5.0
    max_jitter_margin_m: float = 1.0
    jitter_deadband_m: float = 0.3
    unknown_for_s: float = FORECAST_DT_S
    towards_margin_deg: float = 10.0
    enabled: bool = True

    def partners(self, observation: ControlObservation, forecast: Forecast, dt_s: float,
                 robot_radius_m: float, first_sight: np.ndarray | None = None,
                 jitter_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [P, T+1, 2] on the filter's grid (t = 0, dt, ..., horizon), reaches [P, T+1] (centre distances
        that count as touching), and which partners stand for an agent whose velocity is unknown [P] (any overlap
        with them while moving counts)."""
        t = dt_s * np.arange(int(round(self.horizon_s / dt_s)) + 1)
        n_obs = len(np.asarray(observation.agent_positions).reshape(-1, 2))
        jitter = np.zeros(max(n_obs, len(forecast.valid)))
        if jitter_m is not None:
            jitter[: len(jitter_m)] = self.jitter_margin(jitter_m)
        parts = [self._forecast_partners(observation, forecast, t, jitter),
                 self._observed_partners(observation, forecast, t, jitter, first_sight)]
        pos, reach, unknown = (np.concatenate(x) for x in zip(*parts))
        return pos, reach + robot_radius_m + self.margin_m, unknown

    def _forecast_partners(self, observation: ControlObservation, forecast: Forecast, t: np.ndarray,
                           jitter: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every kept mode of every forecast agent at times ``t``, its reach widened for the motion between two
        forecast samples and for the agent's jitter."""
        valid = np.asarray(forecast.valid, bool)
        if not valid.any():
            return np.zeros((0, len(t), 2)), np.zeros((0, len(t))), np.zeros(0, bool)
        future = forecast.positions_at(t)[valid]  # [M, K, T+1, 2]
        prob = np.asarray(forecast.probabilities, float)[valid]
        keep = (prob >= self.probability_floor) | (prob >= prob.max(axis=1, keepdims=True))
        speed = np.linalg.norm(np.diff(forecast.trajectories[valid], axis=2), axis=-1).max(axis=(1, 2)) / forecast.dt_s
        vel = np.asarray(observation.agent_velocities, float).reshape(-1, 2)
        rows = np.flatnonzero(valid)
        seen = rows < len(vel)
        speed[seen] = np.fmax(speed[seen], np.linalg.norm(np.nan_to_num(vel[rows[seen]]), axis=1))
        r = np.asarray(forecast.radius_m, float)[valid] + self.sample_margin(speed, forecast.dt_s) + jitter[rows]
        reach = np.repeat(r[:, None], prob.shape[1], axis=1)[keep]
        return future[keep], np.repeat(reach[:, None], len(t), axis=1), np.zeros(int(keep.sum()), bool)

    def _observed_partners(self, observation: ControlObservation, forecast: Forecast, t: np.ndarray,
                           jitter: np.ndarray, first_sight: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observed agents no forecast holds: at their observed velocity, or, while it is unknown, standing
        where they are with a reach growing at ``unknown_speed_mps`` (the disc they could reach by each time)."""
        obs = np.asarray(observation.agent_positions, float).reshape(-1, 2)
        valid = np.asarray(forecast.valid, bool)
        has_fc = np.zeros(len(obs), bool)
        has_fc[: min(len(valid), len(obs))] = valid[: len(obs)]
        alone = np.isfinite(obs).all(axis=1) & ~has_fc
        new = np.zeros(len(obs), bool) if first_sight is None else np.asarray(first_sight, bool)[: len(obs)]
        known, ghost = np.flatnonzero(alone & ~new), np.flatnonzero(alone & new)
        vel = np.nan_to_num(np.asarray(observation.agent_velocities, float).reshape(-1, 2))
        radius = np.asarray(observation.agent_radius_m, float).reshape(-1)
        rows = np.concatenate([known, ghost])
        v = np.concatenate([vel[known], np.zeros((len(ghost), 2))])
        pos = obs[rows][:, None] + v[:, None] * t[None, :, None]
        between_samples = np.broadcast_to(self.sample_margin(np.linalg.norm(vel[known], axis=1), forecast.dt_s)[:, None],
                                          (len(known), len(t)))
        reachable = np.broadcast_to(self.unknown_speed_mps * t, (len(ghost), len(t)))
        reach = (radius[rows] + jitter[rows])[:, None] + np.concatenate([between_samples, reachable])
        return pos, reach, np.repeat([False, True], [len(known), len(ghost)])

    def sample_margin(self, speed_mps: np.ndarray, forecast_dt_s: float) -> np.ndarray:
        """The reach an agent gets for moving between two forecast samples: speed × dt / 4, at most
        ``max_speed_margin_m`` (also the contact forensics' test of whether a forecast showed a contact)."""
        return np.minimum(self.max_speed_margin_m, np.asarray(speed_mps, float) * forecast_dt_s / 4)

    @classmethod
    def from_options(cls, options: Any) -> "SafetyFilter":
        """The filter a controller's options ask for (``MPCOptions`` / ``SamplingOptions``: the ``safety_*`` fields)."""
        o = options
        return cls(o.safety_probability_floor, o.safety_horizon_s, unknown_speed_mps=o.safety_unknown_speed_mps,
                   max_jitter_margin_m=o.safety_max_jitter_m, jitter_deadband_m=o.safety_jitter_deadband_m,
                   unknown_for_s=o.safety_unknown_for_s, towards_margin_deg=o.safety_towards_margin_deg,
                   enabled=o.safety_filter)

    def tracker(self) -> AgentTracker:
        """The per-episode agent tracker this filter's first-sight rule needs."""
        return AgentTracker(unknown_for_s=self.unknown_for_s)

    def jitter_margin(self, jitter_m: np.ndarray) -> np.ndarray:
        """The extra reach [M] for the agents' observed jitter above ``jitter_deadband_m`` (capped at
        ``max_jitter_margin_m``): a deadband at SDD's usual box wobble widens only the agents that jump."""
        excess = np.maximum(0.0, np.nan_to_num(np.asarray(jitter_m, float)) - self.jitter_deadband_m)
        return np.minimum(self.max_jitter_margin_m, excess)

    def filter(self, command: tuple[float, float], observation: ControlObservation, forecast: Forecast,
               limits: RobotLimits, dt_s: float, first_sight: np.ndarray | None = None,
               jitter_m: np.ndarray | None = None) -> tuple[tuple[float, float], str]:
        """The command to send and '' (unchanged) or the name of the manoeuvre that replaced it."""
        if not self.enabled:
            return command, ""
        partners, reach, unknown = self.partners(observation, forecast, dt_s, limits.radius_m, first_sight, jitter_m)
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
            return at_fault_onsets(paths, partners[:, 1:], reach[:, 1:], dt_s, while_overlapping=True,
                                   any_direction=unknown, start=robot,
                                   towards_margin_rad=np.deg2rad(self.towards_margin_deg))

        if not at_fault(v_cmd[:1], w_cmd[:1])[0]:
            return command, ""
        hit = at_fault(v_cmd[1:], w_cmd[1:])
        for (name, mv, mw), h in zip(moves[1:], hit):
            if not h:
                return (mv, mw), name
        return (limits.v_min_mps, w), f"brake/turn={w:+.2f} (none clear)"
