"""The seed paper's forecaster, part 1: goal model, reward model (max-ent deep IRL), grid planner.

Not registered as a forecaster yet: part 2 (the trajectory generator) plugs on top of
:class:`forecaster.models.p2t.planner.GridPlanner`, which gives sampled goals and grid paths
(cell sequences, also in world pixels) per agent.
"""

from forecaster.models.p2t.grid import GridSpec

__all__ = ["GridSpec"]
