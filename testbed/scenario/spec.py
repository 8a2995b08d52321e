"""``Scenario``: everything that defines one closed-loop episode (see DESIGN.md, scenario scripts)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from testbed.options import check_positive

AGENT_SOURCES = ("annotations", "trajnet", "synthetic")
CROWD_MODES = ("replay", "reactive")


@dataclass(frozen=True)
class RobotLimits:
    """Physical limits of the robot.

    Attributes:
        radius_m: disc radius used for contacts and clearance.
        v_max_mps: forward speed limit (no reversing below v_min_mps).
        v_min_mps: lowest commanded speed (0 = no reversing).
        omega_max_radps: turn-rate limit.
        accel_max_mps2: |dv/dt| limit.
        alpha_max_radps2: |dω/dt| limit.
    """

    radius_m: float = 0.3
    v_max_mps: float = 1.2
    v_min_mps: float = 0.0
    omega_max_radps: float = 1.5
    accel_max_mps2: float = 1.5
    alpha_max_radps2: float = 4.0

    def __post_init__(self) -> None:
        check_positive(self, ("radius_m", "v_max_mps", "omega_max_radps", "accel_max_mps2", "alpha_max_radps2"))
        if not self.v_min_mps <= self.v_max_mps:
            raise ValueError(f"RobotLimits.v_min_mps must be <= v_max_mps={self.v_max_mps}, got {self.v_min_mps}")


@dataclass(frozen=True)
class SyntheticCrowd:
    """The embedded default crowd (CrowdNav-style), used when ``agent_source == 'synthetic'``.

    Attributes:
        layout: ``circle`` (agents start on a circle, goals diametrically opposite) or ``square``.
        num_agents: number of pedestrians.
        radius_m: circle radius / half side of the square.
        speed_mps: preferred walking speed.
        plaza_size_m: side of the empty square plaza (origin at its top-left corner).
    """

    layout: str = "circle"
    num_agents: int = 6
    radius_m: float = 4.0
    speed_mps: float = 1.0
    plaza_size_m: float = 14.0

    def __post_init__(self) -> None:
        if self.layout not in ("circle", "square"):
            raise ValueError(f"SyntheticCrowd.layout must be 'circle' or 'square', got {self.layout!r}")
        if self.num_agents < 0:
            raise ValueError(f"SyntheticCrowd.num_agents must be >= 0, got {self.num_agents}")


@dataclass(frozen=True)
class Scenario:
    """One episode's definition.

    Attributes:
        name: unique within a scenario file (used in episode keys).
        scene_id: ``<scene>_<video>`` of the SDD root, or ``synthetic``.
        agent_source: ``annotations`` (raw 30 fps SDD), ``trajnet`` or ``synthetic``.
        start_s: start time in the video (seconds from frame 0).
        duration_s: time limit of the episode.
        robot_start: (x_m, y_m, theta_rad) in the world frame (metres).
        goal: (x_m, y_m).
        crowd_mode: ``replay`` (agents follow the log, cannot yield) or ``reactive`` (social force near the robot).
        seed: seeds every random choice of the episode (synthetic crowd, noisy forecasters).
        dt_s: simulation step.
        goal_tolerance_m: success radius around the goal.
        robot: robot limits and radius.
        controller: controller name (``mpc``, ``straight``) or ``package.module:ClassName``.
        controller_options: keyword overrides for the controller's options dataclass.
        synthetic: the synthetic crowd, when ``agent_source == 'synthetic'``.
        max_observed_agents: cap on the agents in the observation (nearest first).
        end_on_collision: terminate at the first collision (default: continue, as SocNavBench).
    """

    name: str
    scene_id: str
    agent_source: str = "annotations"
    start_s: float = 0.0
    duration_s: float = 20.0
    robot_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: tuple[float, float] = (1.0, 0.0)
    crowd_mode: str = "replay"
    seed: int = 0
    dt_s: float = 0.1
    goal_tolerance_m: float = 0.5
    robot: RobotLimits = field(default_factory=RobotLimits)
    controller: str = "mpc"
    controller_options: tuple[tuple[str, Any], ...] = ()
    synthetic: SyntheticCrowd = field(default_factory=SyntheticCrowd)
    max_observed_agents: int = 32
    end_on_collision: bool = False

    def __post_init__(self) -> None:
        if self.agent_source not in AGENT_SOURCES:
            raise ValueError(f"Scenario {self.name!r}: agent_source {self.agent_source!r}, expected one of {AGENT_SOURCES}")
        if self.crowd_mode not in CROWD_MODES:
            raise ValueError(f"Scenario {self.name!r}: crowd_mode {self.crowd_mode!r}, expected one of {CROWD_MODES}")
        if not self.duration_s > 0:
            raise ValueError(f"Scenario {self.name!r}: duration_s must be > 0, got {self.duration_s}")
        if not 0 < self.dt_s <= 0.4:
            raise ValueError(f"Scenario {self.name!r}: dt_s must be in (0, 0.4], got {self.dt_s}")
        if self.start_s < 0:
            raise ValueError(f"Scenario {self.name!r}: start_s must be >= 0, got {self.start_s}")
        if len(self.robot_start) != 3 or len(self.goal) != 2:
            raise ValueError(f"Scenario {self.name!r}: robot_start must be (x, y, theta) and goal (x, y)")
        if self.max_observed_agents < 1:
            raise ValueError(f"Scenario {self.name!r}: max_observed_agents must be >= 1")

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.controller_options)

    def with_(self, **changes: Any) -> "Scenario":
        return replace(self, **changes)
