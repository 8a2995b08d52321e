"""``SamplingController`` (``--controller sampling``): a vectorised sampling MPC, the second planner family.

Pred2Nav-style sampled actions with an MPPI-style warm start, no solver: each step,

1. candidates [C, N] of (v, ω) command sequences: a lattice of constant commands (speeds × turn
   rates), the previous best sequence shifted by one step, and that sequence with Gaussian noise;
2. all are rolled out at once (``testbed.control.rollout``, the world's clipped unicycle at the
   MPC step ``step_s``);
3. numpy scores them over samples × slots (agents × modes, the MPC's slots) × steps: tracking of
   the same carrots on the same global path as the MPC (``PathTracking``), heading, control
   effort, obstacle clearance from the cost grid, and per slot the probability-weighted clearance
   violation ``w_j (e + e²)`` (e = required − actual distance) and proximity cost
   ``w_j exp(-(d − d_j) / ℓ)``;
4. the cheapest candidate's first command is sent through the same passive-safety filter
   (``testbed.control.safety``).

Failure paths, counted per episode (``episode_stats``): ``infeasible_steps`` where even the best
candidate violates a likely mode's clearance at its first step (it brakes instead), and
``fallback_steps`` where the brake or the safety filter replaced the sampled command.
There is no solver, so ``solver_failures`` is 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from testbed.control.base import ControlObservation, ControllerStats, Forecast
from testbed.control.mpc_options import MPCOptions as _MPC
from testbed.control.path_tracking import PathTracking
from testbed.control.rollout import rollout
from testbed.control.safety import SafetyFilter
from testbed.control.slots import fill_agent_slots
from testbed.options import check_ranges, from_options
from testbed.scenario.spec import RobotLimits

if TYPE_CHECKING:
    from testbed.scenario.spec import Scenario
    from testbed.world.scene import Scene

__all__ = ["SamplingController", "SamplingOptions"]


@dataclass(frozen=True)
class SamplingOptions:
    """Options of :class:`SamplingController`; the path, slot and safety options mean what they mean in
    ``MPCOptions`` and take its defaults. samples: candidates per step (≥ the lattice of ``lattice_speeds`` × ``lattice_turns``
    + 1); noise_v_mps / noise_w_radps: std of the perturbations of the previous best; w_*: cost weights
    (w_collision on the clearance violation, w_obstacle on the wall clearance violation); seed: the
    noise generator (reset per episode, so episodes reproduce)."""

    horizon_steps: int = _MPC.horizon_steps
    step_s: float = _MPC.step_s
    samples: int = 256
    lattice_speeds: int = 5
    lattice_turns: int = 7
    noise_v_mps: float = 0.3
    noise_w_radps: float = 0.5
    max_agents: int = 20
    max_modes: int = _MPC.max_modes
    consider_radius_m: float = _MPC.consider_radius_m
    min_mode_probability: float = _MPC.min_mode_probability
    safety_margin_m: float = _MPC.safety_margin_m
    static_margin_m: float = _MPC.static_margin_m
    ref_speed_mps: float = _MPC.ref_speed_mps
    grid_cell_m: float = _MPC.grid_cell_m
    preferred_clearance_m: float = _MPC.preferred_clearance_m
    obstacle_spacing_m: float = _MPC.obstacle_spacing_m
    reroute_distance_m: float = _MPC.reroute_distance_m
    stuck_s: float = _MPC.stuck_s
    w_track: float = _MPC.w_track
    w_terminal: float = _MPC.w_terminal
    w_heading: float = _MPC.w_heading
    w_effort: float = 0.05
    w_collision: float = 1000.0
    w_proximity: float = _MPC.w_proximity
    proximity_length_m: float = _MPC.proximity_length_m
    w_obstacle: float = 1000.0
    min_slack_weight: float = _MPC.min_slack_weight
    safety_filter: bool = _MPC.safety_filter
    safety_probability_floor: float = _MPC.safety_probability_floor
    safety_horizon_s: float = _MPC.safety_horizon_s
    safety_unknown_speed_mps: float = _MPC.safety_unknown_speed_mps
    safety_max_jitter_m: float = _MPC.safety_max_jitter_m
    safety_jitter_deadband_m: float = _MPC.safety_jitter_deadband_m
    safety_unknown_for_s: float = _MPC.safety_unknown_for_s
    safety_towards_margin_deg: float = _MPC.safety_towards_margin_deg
    seed: int = 0

    def __post_init__(self) -> None:
        inf = float("inf")
        check_ranges(self, {
            "horizon_steps": (2, 60, False), "step_s": (0.05, 1.0, False), "samples": (2, 100000, False),
            "lattice_speeds": (1, 50, False), "lattice_turns": (1, 50, False), "noise_v_mps": (0.0, 5.0, False),
            "noise_w_radps": (0.0, 10.0, False), "max_agents": (0, 256, False), "max_modes": (1, 20, False),
            "consider_radius_m": (0.0, inf, True), "min_mode_probability": (0.0, 1.0, False),
            "safety_margin_m": (0.0, 2.0, False), "static_margin_m": (0.0, 1.0, False), "ref_speed_mps": (0.0, 5.0, True),
            "proximity_length_m": (0.0, 10.0, True), "min_slack_weight": (0.0, 1.0, True),
            "safety_probability_floor": (0.0, 1.0, False), "safety_horizon_s": (0.1, 10.0, False),
            "safety_unknown_speed_mps": (0.0, 20.0, False), "safety_max_jitter_m": (0.0, 5.0, False),
            "safety_jitter_deadband_m": (0.0, 5.0, False), "safety_unknown_for_s": (0.0, 10.0, False),
            "safety_towards_margin_deg": (0.0, 90.0, False),
            "stuck_s": (0.1, inf, True),
        })  # fmt: skip
        if self.samples < self.lattice_speeds * self.lattice_turns + 1:
            raise ValueError(f"SamplingOptions.samples = {self.samples} must be >= lattice_speeds × lattice_turns + 1 "
                             f"= {self.lattice_speeds * self.lattice_turns + 1}")

    @classmethod
    def from_dict(cls, options: dict[str, Any]) -> "SamplingOptions":
        return from_options(cls, options, "sampling")


class SamplingController(PathTracking):
    """Sampling MPC; see the module docstring. ``stats`` has the per-step compute times (ms)."""

    name = "sampling"

    def __init__(self, options: SamplingOptions | None = None, **overrides: Any):
        self.options = SamplingOptions.from_dict({**asdict(options or SamplingOptions()), **overrides})
        o = self.options
        self.t_s = o.step_s * np.arange(1, o.horizon_steps + 1)
        self.limits, self.dt_s = RobotLimits(), 0.1
        self.safety = SafetyFilter.from_options(o)
        self._tracker = self.safety.tracker()
        self._init_path_tracking()
        self._reset_state()

    def reset(self, scenario: "Scenario", scene: "Scene") -> None:
        self.limits, self.dt_s = scenario.robot, float(scenario.dt_s)
        self._reset_path(scenario, scene)
        self._reset_state()

    def _reset_state(self) -> None:
        self._rng = np.random.default_rng(self.options.seed)
        self._tracker.reset()
        self._best: np.ndarray | None = None  # [N, 2] best (v, ω) sequence of the last step
        self.last_plan: np.ndarray | None = None
        self._stats: dict[str, Any] = {"steps": 0, "fallback_steps": 0, "infeasible": 0, "safety_overrides": 0,
                                       "reroutes": 0, "detours": 0, "step_ms": []}

    @property
    def stats(self) -> dict[str, Any]:
        return {**self._stats, "step_ms": list(self._stats["step_ms"])}

    def episode_stats(self) -> ControllerStats:
        """The ReportsStats protocol: brake/safety fallbacks and infeasible steps; no solver, no solver failures."""
        s = self._stats
        return ControllerStats(s["steps"], s["fallback_steps"], 0, s["infeasible"])

    def planned_states(self) -> np.ndarray | None:
        return self.last_plan

    # ---------------------------------------------------------------- step
    def act(self, observation: ControlObservation, forecast: Forecast) -> tuple[float, float]:
        if self.path is None:
            raise RuntimeError("SamplingController.act called before reset(scenario, scene)")
        import time

        t0 = time.perf_counter()
        o, lim = self.options, self.limits
        robot = np.asarray(observation.robot, float)
        self._stats["steps"] += 1
        self._detour_if_stuck(observation)
        carrot_s = self._carrots(robot[:2])
        slots = fill_agent_slots(robot[:2], observation, forecast, self.t_s, o.max_agents * o.max_modes, o.max_modes,
                                 o.consider_radius_m, o.min_mode_probability, lim.radius_m, o.safety_margin_m, lim.v_max_mps)
        v_cmd, w_cmd = self._candidates(robot)
        paths = rollout(robot, v_cmd, w_cmd, lim, o.step_s)
        cost, first_violation = self._cost(paths, v_cmd, w_cmd, carrot_s, slots)
        best = int(np.argmin(cost))
        self._best = np.stack([v_cmd[best], w_cmd[best]], axis=1)
        self.last_plan = paths[best]
        command = (float(v_cmd[best, 0]), float(w_cmd[best, 0]))
        braked = first_violation[best] > 0.15  # the MPC's infeasible_slack_m: no candidate keeps a likely mode clear
        if braked:
            self._stats["infeasible"] += 1
            command = (lim.v_min_mps, float(w_cmd[best, 0]))
        command, override = self.safety.filter(command, observation, forecast, lim, self.dt_s,
                                               *self._tracker.update(observation, self.dt_s))
        self._stats["safety_overrides"] += bool(override)
        self._stats["fallback_steps"] += bool(override) or braked
        self._stats["step_ms"].append(1e3 * (time.perf_counter() - t0))
        return command

    def _candidates(self, robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """v, ω command sequences [C, N]: the lattice, the shifted previous best, and its perturbations."""
        o, lim = self.options, self.limits
        n = o.horizon_steps
        vs = np.linspace(lim.v_min_mps, lim.v_max_mps, o.lattice_speeds)
        ws = np.linspace(-lim.omega_max_radps, lim.omega_max_radps, o.lattice_turns)
        lattice = np.array([(v, w) for v in vs for w in ws])
        prev = np.vstack([self._best[1:], self._best[-1:]]) if self._best is not None else np.tile([robot[3], robot[4]], (n, 1))
        noisy = o.samples - len(lattice) - 1
        noise = self._rng.normal(size=(noisy, n, 2)) * np.array([o.noise_v_mps, o.noise_w_radps])
        seqs = np.concatenate([np.repeat(lattice[:, None], n, axis=1), prev[None], prev[None] + noise])
        seqs[..., 0] = np.clip(seqs[..., 0], lim.v_min_mps, lim.v_max_mps)
        seqs[..., 1] = np.clip(seqs[..., 1], -lim.omega_max_radps, lim.omega_max_radps)
        return seqs[..., 0], seqs[..., 1]

    def _relevant_pairs(self, robot_xy: np.ndarray, slots) -> tuple[np.ndarray, np.ndarray]:
        """(slot, step) index pairs where the slot's agent is within reach of some candidate: no roll-out
        is farther than v_max·t from the robot, and the proximity cost is < 1e-4 beyond ~9 decay lengths.
        Pruning them is exact to that tolerance and what keeps 20 agents × 5 modes inside 10 ms."""
        o = self.options
        used = slots.agent >= 0
        gap = np.linalg.norm(slots.positions - robot_xy[None, None], axis=-1)  # [S, N]
        reach = self.limits.v_max_mps * self.t_s[None] + slots.clearance_m[:, None] + 9.0 * o.proximity_length_m
        return np.nonzero(used[:, None] & (gap <= reach))

    def _cost(self, paths: np.ndarray, v_cmd: np.ndarray, w_cmd: np.ndarray, carrot_s: np.ndarray, slots) -> tuple[np.ndarray, np.ndarray]:
        """Cost [C] of each roll-out and its largest clearance violation of a likely mode at step 1 [C]."""
        o = self.options
        pos, th = paths[:, 1:, :2], paths[:, 1:, 2]  # [C, N, 2], [C, N]
        carrot = self.path.sample(carrot_s)
        tangent = self.path.tangent(carrot_s)
        err = ((pos - carrot[None]) ** 2).sum(-1)
        cost = o.w_track * err.sum(1) + o.w_terminal * err[:, -1]
        cost += o.w_heading * (1 - np.cos(th) * tangent[None, :, 0] - np.sin(th) * tangent[None, :, 1]).sum(1)
        cost += o.w_effort * (np.diff(v_cmd, axis=1) ** 2 + np.diff(w_cmd, axis=1) ** 2).sum(1)
        grid = self.grid
        rows = np.clip((pos[..., 1] / grid.cell_m).astype(int), 0, grid.shape[0] - 1)
        cols = np.clip((pos[..., 0] / grid.cell_m).astype(int), 0, grid.shape[1] - 1)
        wall = np.maximum(0.0, grid.inflate_m - grid.clearance_m[rows, cols])
        cost += o.w_obstacle * (wall + wall**2).sum(1)
        first = np.zeros(len(paths))
        s_idx, k_idx = self._relevant_pairs(paths[0, 0, :2], slots)
        if s_idx.size:
            # [C, P] over the (slot, step) pairs in reach, float32 (cm-level errors; half the memory traffic)
            p32, a32 = pos.astype(np.float32), slots.positions.astype(np.float32)
            dx = p32[:, k_idx, 0] - a32[s_idx, k_idx, 0]
            dy = p32[:, k_idx, 1] - a32[s_idx, k_idx, 1]
            d = np.sqrt(dx * dx + dy * dy)
            need, w = slots.clearance_m[s_idx].astype(np.float32), slots.weight[s_idx].astype(np.float32)
            viol = np.maximum(0.0, need - d)
            cost += o.w_collision * ((viol + viol * viol) @ np.maximum(w, np.float32(o.min_slack_weight)))
            cost += o.w_proximity * (np.exp((need - d) / np.float32(o.proximity_length_m)) @ w)
            likely = (k_idx == 0) & (w >= 0.5)
            if likely.any():
                first = viol[:, likely].max(axis=1)
        return cost, first
