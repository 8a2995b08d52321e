"""``Contact``: the one contact type — onset facts, and the end time once the robot and its partner separate."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

AT_FAULT_SPEED_MPS = 0.1  # DESIGN.md: at-fault needs the robot faster than this, moving towards the partner


@dataclass(frozen=True)
class Contact:
    """A robot contact with an agent or the static obstacles.

    Attributes:
        time_s: episode time of the step end at which the overlap was first detected (onset).
        kind: ``agent`` or ``obstacle``.
        agent_id: the agent's track id, −1 for obstacles (all obstacles are one partner).
        agent_class: the agent's class (``Pedestrian``, ``Biker``, ...) or ``obstacle``.
        robot_speed_mps: |v| of the robot over the onset step.
        relative_bearing_rad: direction of the partner (agent centre / nearest obstacle point) in the
            robot frame at onset, in (−π, π], 0 = straight ahead.
        at_fault: robot faster than 0.1 m/s with a velocity component towards the partner at onset.
        end_s: time of the step end at which they had separated (None: still touching at the end).
        obstacle_index: index into ``scene.obstacles`` of the polygon touched (−1 for agents or unknown).
    """

    time_s: float
    kind: str
    agent_id: int
    agent_class: str
    robot_speed_mps: float
    relative_bearing_rad: float
    at_fault: bool
    end_s: float | None = None
    obstacle_index: int = -1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
