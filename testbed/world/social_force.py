"""Social-force pedestrians: the force model (shared with the reactive SDD crowd) and the embedded synthetic crowd.

Each agent relaxes towards a desired velocity with time constant τ (Helbing & Molnár 1995,
"Social force model for pedestrian dynamics", Phys. Rev. E 51, 4282) and is repelled by
every other disc, the robot included, with the interaction of Moussaïd, Helbing, Garnier,
Johansson, Combe & Theraulaz (2009), "Experimental study of the behavioural mechanisms
underlying self-organization in human crowds", Proc. R. Soc. B 276, 2755. With
e = unit vector towards the other, D = λ(v_self − v_other) + e, t = D/|D|, n = t's left
normal, θ = signed angle from t to e and B = γ|D|:

    f = −A·exp(−d/B)·[exp(−(n′Bθ)²)·t + K·exp(−(nBθ)²)·n],   K = sign(θ) (+1 at θ = 0)

so an agent slows down for what it is closing on and turns away from it, earlier for fast
approaches (B grows with the relative speed). Here d is the centre distance less the radii in
excess of two pedestrians' (0.3 m each): exactly Moussaïd's distance for two pedestrians,
shorter for bigger discs (bikes, carts, cars, the robot if wider). Integration is
semi-implicit Euler at the simulation step, speeds capped at ``max_speed_factor`` × the
desired speed (Helbing & Molnár's v_max = 1.3 v⁰). There are no wall forces (see crowd.py).

The synthetic crowd is CrowdNav's (Chen et al. 2019, "Crowd-Robot Interaction", ICRA)
circle-crossing / square-crossing setup with these pedestrians instead of ORCA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.options import check_positive
from testbed.scenario.spec import SyntheticCrowd


@dataclass(frozen=True)
class SocialForceParams:
    """Social-force constants.

    Attributes:
        tau_s: relaxation time towards the desired velocity, 0.5 s (Helbing & Molnár 1995).
        strength_mps2: A, interaction strength, 4.5 m/s² (Moussaïd et al. 2009).
        gamma: γ, range growth with the interaction vector |D|, 0.35 (Moussaïd et al. 2009).
        n: angular decay of the turning term, 2.0 (Moussaïd et al. 2009).
        n_prime: angular decay of the slowing term, n′ = 3.0 (Moussaïd et al. 2009).
        lambda_velocity: λ, weight of the relative velocity in D, 2.0 (Moussaïd et al. 2009).
        robot_strength_mps2: A for the robot (ours: the robot is avoided like a pedestrian).
        reference_radius_m: pedestrian radius the distances are referred to (0.3 m).
        max_speed_factor: speed cap as a multiple of the desired speed, 1.3 (Helbing & Molnár 1995).
    """

    tau_s: float = 0.5
    strength_mps2: float = 4.5
    gamma: float = 0.35
    n: float = 2.0
    n_prime: float = 3.0
    lambda_velocity: float = 2.0
    robot_strength_mps2: float = 4.5
    reference_radius_m: float = 0.3
    max_speed_factor: float = 1.3

    def __post_init__(self) -> None:
        check_positive(self, ("tau_s", "gamma", "max_speed_factor"))


def interaction(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, other_pos: np.ndarray, other_vel: np.ndarray,
                other_radius: np.ndarray, strength: float, params: SocialForceParams) -> np.ndarray:
    """Summed Moussaïd et al. (2009) interaction [N, 2] (m/s²) on N discs from M others, vectorised over all pairs.

    A pair at the same point has no direction and gives no force, so ``other_pos`` may include
    the agents themselves.
    """
    if len(pos) == 0 or len(other_pos) == 0:
        return np.zeros((len(pos), 2))
    diff = other_pos[None, :, :] - pos[:, None, :]  # [N, M, 2], towards the other
    dist = np.linalg.norm(diff, axis=2)
    real = dist > 1e-9
    e = np.where(real[..., None], diff / np.maximum(dist, 1e-9)[..., None], 0.0)
    d = np.maximum(dist - (radius[:, None] + other_radius[None, :] - 2 * params.reference_radius_m), 0.0)
    big_d = params.lambda_velocity * (vel[:, None, :] - other_vel[None, :, :]) + e
    d_len = np.linalg.norm(big_d, axis=2)
    t = big_d / np.maximum(d_len, 1e-9)[..., None]
    nrm = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    theta = np.arctan2(t[..., 0] * e[..., 1] - t[..., 1] * e[..., 0], (t * e).sum(axis=2))  # from t to e
    b = np.maximum(params.gamma * d_len, 1e-6)
    base = strength * np.exp(-d / b) * real
    k = np.where(theta >= 0, 1.0, -1.0)
    f = -(base * np.exp(-(params.n_prime * b * theta) ** 2))[..., None] * t \
        - (base * k * np.exp(-(params.n * b * theta) ** 2))[..., None] * nrm
    return f.sum(axis=1)


def social_force_step(pos: np.ndarray, vel: np.ndarray, v_des: np.ndarray, radius: np.ndarray,
                      others_pos: np.ndarray, others_vel: np.ndarray, others_radius: np.ndarray,
                      robot_xy: np.ndarray | None, robot_vel: np.ndarray, robot_radius_m: float, v_max: np.ndarray,
                      params: SocialForceParams, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One semi-implicit Euler step of N social-force agents; returns (positions, velocities) [N, 2].

    ``others_*`` are the discs that repel them (may include themselves); ``robot_xy`` None
    means they ignore the robot; ``v_max`` [N] caps each one's speed.
    """
    acc = (v_des - vel) / params.tau_s
    acc = acc + interaction(pos, vel, radius, others_pos, others_vel, others_radius, params.strength_mps2, params)
    if robot_xy is not None:
        acc = acc + interaction(pos, vel, radius, np.asarray(robot_xy, float)[None], np.asarray(robot_vel, float)[None],
                                np.array([robot_radius_m]), params.robot_strength_mps2, params)
    vel_new = vel + acc * dt_s
    speed = np.linalg.norm(vel_new, axis=1)
    vel_new = vel_new * np.where(speed > v_max, v_max / np.maximum(speed, 1e-9), 1.0)[:, None]
    return pos + vel_new * dt_s, vel_new


class SocialForceCrowd:
    """The synthetic crowd: CrowdNav circle/square crossing with social-force pedestrians.

    Agents start at rest, walk to their goal at ``speed_mps`` and, on arrival, turn back to
    where they started, so the crowd keeps crossing for the whole episode. In ``replay`` mode
    they ignore the robot (CrowdNav's invisible-robot setting: they cannot yield); in
    ``reactive`` mode the robot repels them like a pedestrian. There is no log: their future
    is unknown, so ``logged`` is all NaN and there is no history before the start.
    """

    def __init__(self, cfg: SyntheticCrowd, mode: str, dt_s: float, seed: int, robot_start: np.ndarray,
                 goal: np.ndarray, robot_radius_m: float, radius_m: float, params: SocialForceParams,
                 history_steps: int, discomfort_m: float = 0.2, engage_accel_mps2: float = 0.045) -> None:
        self.dt_s = dt_s
        self.history_steps = history_steps
        self.params = params
        self.sees_robot = mode == "reactive"
        self.engage_accel_mps2 = engage_accel_mps2
        self.speed_mps = float(cfg.speed_mps)
        n = cfg.num_agents
        self.ids = np.arange(n)
        self.classes = np.array(["Pedestrian"] * n, dtype=object).astype(str)
        self.radius_m = np.full(n, float(radius_m))
        start, end = place_crossing_agents(cfg, np.random.default_rng(seed), radius_m, np.asarray(robot_start, float)[:2],
                                           np.asarray(goal, float), robot_radius_m, discomfort_m)
        self.positions = start.copy()
        self.velocities = np.zeros((n, 2))
        self.reacting = np.zeros(n, dtype=bool)
        self._start, self._goal = start, end

    @property
    def present(self) -> np.ndarray:
        return np.ones(len(self.ids), dtype=bool)

    def history_prefix(self) -> np.ndarray:
        return np.full((len(self.ids), self.history_steps, 2), np.nan)

    def logged(self, steps: np.ndarray) -> np.ndarray:
        return np.full((len(self.ids), len(steps), 2), np.nan)

    def advance(self, robot_xy: np.ndarray, robot_radius_m: float, robot_vel: np.ndarray) -> None:
        """Move every agent one step (the robot's state is the one at the start of the step)."""
        if len(self.ids) == 0:
            return
        arrived = np.linalg.norm(self._goal - self.positions, axis=1) < self.radius_m
        if arrived.any():
            self._start[arrived], self._goal[arrived] = self._goal[arrived].copy(), self._start[arrived].copy()
        to_goal = self._goal - self.positions
        dist = np.linalg.norm(to_goal, axis=1)
        v_des = to_goal / np.maximum(dist, 1e-9)[:, None] * np.minimum(self.speed_mps, dist / self.params.tau_s)[:, None]
        v_max = np.full(len(self.ids), self.params.max_speed_factor * self.speed_mps)
        if self.sees_robot:  # for display: agents the robot noticeably pushes
            f = interaction(self.positions, self.velocities, self.radius_m, np.asarray(robot_xy, float)[None],
                            np.asarray(robot_vel, float)[None], np.array([robot_radius_m]), self.params.robot_strength_mps2,
                            self.params)
            self.reacting = np.linalg.norm(f, axis=1) > self.engage_accel_mps2
        self.positions, self.velocities = social_force_step(
            self.positions, self.velocities, v_des, self.radius_m, self.positions, self.velocities, self.radius_m,
            robot_xy if self.sees_robot else None, robot_vel, robot_radius_m, v_max, self.params, self.dt_s)


def place_crossing_agents(cfg: SyntheticCrowd, rng: np.random.Generator, radius_m: float, robot_start: np.ndarray,
                          robot_goal: np.ndarray, robot_radius_m: float, discomfort_m: float = 0.2,
                          max_tries: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Starts and goals [N, 2] as CrowdNav's generator: rejection sampling keeps every start and goal
    ``radius + radius + discomfort`` away from the others' and from the robot's start and goal.

    Circle: start on the circle (angle uniform, position jitter ±0.5 v_pref), goal diametrically
    opposite. Square: start on a random side of a square of half-width ``radius_m``, goal on the
    other side. Coordinates are centred on the plaza.
    """
    centre = np.full(2, cfg.plaza_size_m / 2.0)
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    taken = [(robot_start, robot_radius_m), (robot_goal, robot_radius_m)]
    for i in range(cfg.num_agents):
        for _ in range(max_tries):
            if cfg.layout == "circle":
                angle = rng.uniform(0.0, 2 * np.pi)
                noise = (rng.random(2) - 0.5) * cfg.speed_mps
                rel = cfg.radius_m * np.array([np.cos(angle), np.sin(angle)]) + noise
                s, g = centre + rel, centre - rel
            else:
                sign = -1.0 if rng.random() > 0.5 else 1.0
                s = centre + np.array([rng.random() * cfg.radius_m * sign, (rng.random() - 0.5) * 2 * cfg.radius_m])
                g = centre + np.array([rng.random() * cfg.radius_m * -sign, (rng.random() - 0.5) * 2 * cfg.radius_m])
            clear = all(min(np.linalg.norm(s - p), np.linalg.norm(g - p)) >= radius_m + r + discomfort_m for p, r in taken)
            inside = np.all((np.stack([s, g]) > radius_m) & (np.stack([s, g]) < cfg.plaza_size_m - radius_m))
            if clear and inside:
                break
        else:
            raise ValueError(f"SyntheticCrowd: cannot place agent {i} of {cfg.num_agents} on a {cfg.layout} of radius "
                             f"{cfg.radius_m} m without overlaps after {max_tries} tries; "
                             "expected fewer agents or a larger radius")
        starts.append(s)
        goals.append(g)
        taken += [(s, radius_m), (g, radius_m)]
    shape = (cfg.num_agents, 2)
    return np.asarray(starts, float).reshape(shape), np.asarray(goals, float).reshape(shape)
