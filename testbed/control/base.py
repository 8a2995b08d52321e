"""The controller contract: ``reset(scenario, scene)`` then ``act(observation, forecast) -> (v, ω)``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from testbed.scenario.spec import Scenario
    from testbed.world.scene import Scene


@dataclass(frozen=True)
class Forecast:
    """Predicted agent futures as the controller sees them (M = observation slots).

    Attributes:
        trajectories: float [M, K, 13, 2] metres; step 0 is each agent's position when the
            forecast was issued, steps 1..12 the prediction, ``dt_s`` apart (an oracle with a finer step: 1 + 4.8 s /
            ``dt_s`` steps).
        probabilities: float [M, K], rows sum to 1 for valid slots.
        radius_m: float [M] agent disc radii.
        valid: bool [M], True where the slot holds an agent with a forecast.
        age_s: seconds since the forecast was issued (step 0 time = now - age_s).
        dt_s: spacing of the forecast steps (0.4 s; an oracle's ``future_dt_s``).
    """

    trajectories: np.ndarray
    probabilities: np.ndarray
    radius_m: np.ndarray
    valid: np.ndarray
    age_s: float = 0.0
    dt_s: float = 0.4

    def aligned_to(self, forecast_ids: np.ndarray, slot_ids: np.ndarray) -> "Forecast":
        """The same forecast re-indexed onto observation slots: row i is the agent ``slot_ids[i]``
        (invalid where that agent has no forecast or the slot is empty)."""
        row_of = {int(a): r for r, a in enumerate(np.asarray(forecast_ids).tolist())}
        rows = np.array([row_of.get(int(a), -1) if a >= 0 else -1 for a in slot_ids], dtype=int)
        valid = rows >= 0
        _, k, steps, _ = self.trajectories.shape
        traj = np.zeros((len(rows), k, steps, 2))
        prob = np.full((len(rows), k), 1.0 / k)
        radius = np.zeros(len(rows))
        traj[valid] = self.trajectories[rows[valid]]
        prob[valid] = self.probabilities[rows[valid]]
        radius[valid] = self.radius_m[rows[valid]]
        return Forecast(traj, prob, radius, valid, self.age_s, self.dt_s)

    @staticmethod
    def empty(k: int = 1) -> "Forecast":
        return Forecast(np.zeros((0, k, 13, 2)), np.zeros((0, k)), np.zeros(0), np.zeros(0, bool))

    def positions_at(self, t_s: np.ndarray) -> np.ndarray:
        """Linear interpolation of every mode at times ``t_s`` [T] from now: [M, K, T, 2] (held after the end)."""
        grid = self.age_s + np.asarray(t_s, dtype=float)
        idx = np.clip(grid / self.dt_s, 0.0, self.trajectories.shape[2] - 1.0)
        lo = np.floor(idx).astype(int)
        hi = np.minimum(lo + 1, self.trajectories.shape[2] - 1)
        w = (idx - lo)[None, None, :, None]
        return self.trajectories[:, :, lo] * (1 - w) + self.trajectories[:, :, hi] * w


@dataclass(frozen=True)
class ControlObservation:
    """What a controller sees each step.

    Attributes:
        time_s: seconds since the episode start.
        robot: float [5] x_m, y_m, theta_rad, v_mps, omega_radps.
        goal: float [2] metres.
        agent_positions: float [M, 2] current positions of the observed agents (NaN for empty slots).
        agent_velocities: float [M, 2] current velocities (m/s; NaN for empty slots).
        agent_radius_m: float [M].
        agent_ids: int [M] ids of the agents in the slots (-1 for empty slots), or None.
    """

    time_s: float
    robot: np.ndarray
    goal: np.ndarray
    agent_positions: np.ndarray
    agent_velocities: np.ndarray
    agent_radius_m: np.ndarray
    agent_ids: np.ndarray | None = None


@dataclass(frozen=True)
class ControllerStats:
    """What a controller reports about one episode (since its last ``reset``).

    Attributes:
        steps: ``act`` calls.
        fallback_steps: steps where its primary method failed and a fallback acted (e.g. MPC braking).
        solver_failures: solver calls that failed (an MPC step may try two solvers).
        infeasible_steps: steps whose problem was infeasible (e.g. an agent on top of the robot).
    """

    steps: int = 0
    fallback_steps: int = 0
    solver_failures: int = 0
    infeasible_steps: int = 0


@runtime_checkable
class ReportsStats(Protocol):
    """A controller that counts its failures and fallbacks (recorded per episode)."""

    def episode_stats(self) -> ControllerStats: ...


@runtime_checkable
class ReportsPlan(Protocol):
    """A controller that exposes the states it planned at the last ``act`` (drawn in videos, kept on request)."""

    def planned_states(self) -> np.ndarray | None:
        """float [N+1, 5] world-frame x, y, θ, v, ω of the last plan, or None."""
        ...


@runtime_checkable
class Controller(Protocol):
    """A robot planner. ``act`` returns the (v, ω) command for the next simulation step."""

    name: str

    def reset(self, scenario: "Scenario", scene: "Scene") -> None: ...

    def act(self, observation: ControlObservation, forecast: Forecast) -> tuple[float, float]: ...
