"""Scenarios: the frozen definition of an episode and the robot's limits (``spec``), and loading scenario
files (``loader``). Helpers that place robots in crowds are in ``testbed.placement``."""

from testbed.scenario.spec import AGENT_SOURCES, CROWD_MODES, RobotLimits, Scenario, SyntheticCrowd

__all__ = ["AGENT_SOURCES", "CROWD_MODES", "RobotLimits", "Scenario", "SyntheticCrowd"]
