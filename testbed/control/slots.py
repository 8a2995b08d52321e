"""Fixed-size agent × mode slots for the MPC (the NLP never changes shape).

Each step the agents whose current or predicted position (any mode above ``min_probability``,
over the horizon) comes within ``consider_radius_m`` of the robot are taken closest first; for each, its
modes with probability >= ``min_probability`` (most likely first, at most ``max_modes``)
fill the next slots until ``n_slots`` are used. Each slot carries the mode's positions on the
MPC time grid (``Forecast.positions_at``), the required centre distance
``robot_radius + agent_radius + margin`` and a weight = the mode's probability relative to
the agent's most likely mode (1 for the most likely mode, 0.05/0.95 ≈ 0.05 for a rare one).

The constraint only holds at the MPC steps, ``step_s`` apart; between two steps the relative
motion covers up to ``2h = (v_agent + v_robot_max) · step_s``. Enforcing the distance
``sqrt(d² + h²)`` at the steps keeps ``d`` in between (for straight relative motion), so each
slot's clearance is inflated that way (≈ 6 cm for a 1.2 m/s head-on pedestrian at 0.3 s steps).
Unused slots are parked far away with weight 0. An observed agent without a valid forecast
gets one slot, predicted to stay where it is, with weight 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.control.base import ControlObservation, Forecast

PARK_OFFSET_M = 1.0e3  # parked slots sit this far from the robot (in x and y)


@dataclass(frozen=True)
class AgentSlots:
    """Slot contents for one MPC solve (S = number of slots, N = horizon steps).

    Attributes:
        positions: float [S, N, 2] predicted positions at the MPC steps 1..N (metres).
        clearance_m: float [S] required centre-to-centre distance (0 for parked slots).
        weight: float [S] relative mode probability in [0, 1] (0 for parked slots).
        agent: int [S] observation slot of the agent, -1 when parked.
        mode: int [S] mode index, -1 when parked or for an agent without a forecast.
    """

    positions: np.ndarray
    clearance_m: np.ndarray
    weight: np.ndarray
    agent: np.ndarray
    mode: np.ndarray

    @property
    def n_used(self) -> int:
        return int((self.agent >= 0).sum())


def fill_agent_slots(
    robot_xy: np.ndarray,
    observation: ControlObservation,
    forecast: Forecast,
    t_s: np.ndarray,
    n_slots: int,
    max_modes: int,
    consider_radius_m: float,
    min_probability: float,
    robot_radius_m: float,
    margin_m: float,
    robot_speed_max_mps: float = 0.0,
    mode_selection: str = "probable",
) -> AgentSlots:
    """Fill ``n_slots`` agent × mode slots for MPC step times ``t_s`` [N] (seconds from now); each agent's
    modes are chosen by ``mode_selection`` (:func:`probable_modes` or :func:`covering_modes`).

    Long because ranking, assigning and parking the agent × mode slots is one vectorised pass over shared arrays."""
    n = len(t_s)
    step_s = float(t_s[1] - t_s[0]) if n > 1 else float(t_s[0])
    robot_xy = np.asarray(robot_xy, dtype=float)
    positions = np.tile(robot_xy + PARK_OFFSET_M, (n_slots, n, 1))
    clearance = np.zeros(n_slots)
    weight = np.zeros(n_slots)
    agent = np.full(n_slots, -1)
    mode = np.full(n_slots, -1)
    if n_slots == 0:
        return AgentSlots(positions, clearance, weight, agent, mode)

    obs_pos = np.asarray(observation.agent_positions, dtype=float).reshape(-1, 2)
    m_obs = len(obs_pos)
    m_fc = len(forecast.valid)
    m = max(m_obs, m_fc)
    current = np.full((m, 2), np.nan)
    current[:m_obs] = obs_pos
    has_fc = np.zeros(m, dtype=bool)
    future = None
    if m_fc:
        has_fc[:m_fc] = np.asarray(forecast.valid, dtype=bool)
        future = forecast.positions_at(t_s)  # [M, K, N, 2]
        now = forecast.positions_at(np.zeros(1))[:, :, 0]  # [M, K, 2]
        # where the observation has no position, use the forecast's (mode 0) position now
        fill = has_fc[:m_fc] & ~np.isfinite(current[:m_fc]).all(axis=1)
        current[:m_fc][fill] = now[fill, 0]
    radius = np.full(m, 0.3)
    r_obs = np.asarray(observation.agent_radius_m, dtype=float).ravel()
    radius[: len(r_obs)] = np.where(np.isfinite(r_obs), r_obs, 0.3)
    if m_fc:
        r_fc = np.asarray(forecast.radius_m, dtype=float).ravel()
        use = has_fc[:m_fc] & np.isfinite(r_fc)
        radius[:m_fc][use] = r_fc[use]

    dist = np.linalg.norm(current - robot_xy[None], axis=1)
    if future is not None:
        # rank by the closest predicted approach over the horizon (any likely mode), so a fast biker
        # or car heading for the robot gets a slot before it is within the radius
        p_ok = np.asarray(forecast.probabilities, dtype=float) >= min_probability  # [M_fc, K]
        d_pred = np.linalg.norm(future - robot_xy, axis=-1).min(axis=2)  # [M_fc, K]
        d_pred = np.where(p_ok & np.isfinite(d_pred), d_pred, np.inf).min(axis=1)
        use = has_fc[:m_fc]
        dist[:m_fc][use] = np.fmin(dist[:m_fc][use], d_pred[use])
    known = np.isfinite(dist) & (dist <= consider_radius_m)
    order = [i for i in np.argsort(np.where(known, dist, np.inf), kind="stable") if known[i]]

    s = 0
    for i in order:
        if s >= n_slots:
            break
        picks: list[tuple[int, float, np.ndarray]] = []
        if has_fc[i] and future is not None:
            probs = np.asarray(forecast.probabilities[i], dtype=float)
            traj_ok = np.isfinite(future[i]).all(axis=(1, 2))
            p = np.where(traj_ok & np.isfinite(probs), probs, -1.0)
            choose = covering_modes if mode_selection == "cover" else probable_modes
            picks = [(k, w, future[i, k]) for k, w in choose(p, future[i], max_modes, min_probability)]
        if not picks:  # observed but not (validly) forecast: assume it stays put
            picks = [(-1, 1.0, np.tile(current[i], (n, 1)))]
        for k, w, traj in picks:
            if s >= n_slots:
                break
            positions[s] = traj
            d = robot_radius_m + radius[i] + margin_m
            v_agent = float(np.linalg.norm(np.diff(traj, axis=0), axis=1).max() / step_s) if n > 1 else 0.0
            h = 0.5 * (v_agent + robot_speed_max_mps) * step_s
            clearance[s] = np.sqrt(d * d + h * h)
            weight[s] = w
            agent[s] = i
            mode[s] = k
            s += 1
    return AgentSlots(positions, clearance, weight, agent, mode)


def probable_modes(p: np.ndarray, traj: np.ndarray, max_modes: int, min_probability: float) -> list[tuple[int, float]]:
    """The ``max_modes`` most probable modes (ties in forecast order), those under ``min_probability`` left
    out but the first; weights relative to the most probable. ``p`` [K] (negative: unusable mode)."""
    ranked = np.argsort(-p, kind="stable")
    p_max = p[ranked[0]]
    return [(int(k), float(p[k] / p_max) if p_max > 0 else 1.0) for k in ranked[:max_modes]
            if p[k] >= 0 and (p[k] >= min_probability or k == ranked[0])]


def covering_modes(p: np.ndarray, traj: np.ndarray, max_modes: int, min_probability: float) -> list[tuple[int, float]]:
    """``max_modes`` modes that cover the forecast's spread, not just its peak: the most probable first, then
    each time the mode with the most probability × distance (mean over the horizon) to the modes already
    chosen. Every usable mode's probability then goes to its nearest chosen one, and the weights are those
    merged masses relative to the largest.

    Why: with 20 modes the 3 most probable may hold under half the mass and all lie on one side, so the
    slots would plan against a part of the forecast (for p2t, not its constant-velocity mode; for cv-noise,
    the noise-free extrapolation and two samples next to it). ``traj`` [K, N, 2]; ``p`` [K] (negative:
    unusable)."""
    usable = p >= 0
    if not usable.any():
        return []
    candidates = usable & (p >= min_probability)
    first = int(np.argmax(np.where(usable, p, -np.inf)))
    candidates[first] = True
    gap = np.linalg.norm(traj[:, None] - traj[None], axis=-1).mean(axis=-1)  # [K, K] mean distance
    chosen = [first]
    while len(chosen) < min(max_modes, int(candidates.sum())):
        score = np.where(candidates, np.maximum(p, 0.0) * gap[:, chosen].min(axis=1), -np.inf)
        score[chosen] = -np.inf
        best = int(np.argmax(score))
        if not np.isfinite(score[best]) or score[best] <= 0:
            break
        chosen.append(best)
    owner = np.argmin(gap[:, chosen], axis=1)  # nearest chosen mode of every mode
    mass = np.array([np.maximum(p, 0.0)[usable & (owner == j)].sum() for j in range(len(chosen))])
    top = mass.max()
    return [(k, float(m / top) if top > 0 else 1.0) for k, m in zip(chosen, mass)]


def nearest_per_stage(slots: AgentSlots, plan_xy: np.ndarray, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions [R, N, 2], clearance_m [R, N], weight [R, N]) for an NLP with ``n_rows`` = R agent
    rows per stage: at each MPC step k the R slots whose disc comes nearest the plan ``plan_xy``
    [N, 2] (the warm start at steps 1..N), by distance minus clearance; parked slots sort last.

    Why: a slot matters at the steps where it is near the robot's path, and the solver's cost grows
    with the rows per stage, not with the slots behind them; so 20 agents × 3 modes can be
    constrained through 30 rows per stage."""
    order = stage_order(slots, plan_xy, n_rows)
    return take_stage_rows(order, slots.positions), slots.clearance_m[order], slots.weight[order]


def take_stage_rows(order: np.ndarray, per_stage: np.ndarray) -> np.ndarray:
    """[R, N, ...]: ``per_stage`` [S, N, ...] (a value per slot and MPC step) at the slots ``order`` [R, N]
    gives each row and step (:func:`stage_order`)."""
    return per_stage[order, np.arange(order.shape[1])[None]]


def stage_order(slots: AgentSlots, plan_xy: np.ndarray, n_rows: int) -> np.ndarray:
    """[R, N]: the slot held by row r at MPC step k in :func:`nearest_per_stage`."""
    s_n = slots.positions.shape[0]
    if not 0 < n_rows <= s_n:
        raise ValueError(f"nearest_per_stage: need 0 < n_rows <= {s_n} slots, got {n_rows}")
    gap = np.linalg.norm(slots.positions - np.asarray(plan_xy, float)[None], axis=-1) - slots.clearance_m[:, None]
    gap[slots.agent < 0] = np.inf
    return np.argsort(gap, axis=0, kind="stable")[:n_rows]
