"""loopcast testbed: closed-loop robot navigation among replayed SDD crowds."""

from testbed.robot import RobotLimits
from testbed.scenario import Scenario, SyntheticCrowd

__all__ = ["RobotLimits", "Scenario", "SyntheticCrowd"]
