"""loopcast testbed: closed-loop robot navigation among replayed SDD crowds.

Importing it registers the gymnasium ids ``loopcast/SDDCrowdNav-v0`` and ``loopcast/CircleCrossing-v0``
(the classes load only when ``gym.make`` builds one), as highway-env does on ``import highway_env``.
"""

from testbed.scenario.spec import RobotLimits, Scenario, SyntheticCrowd

ENV_IDS = {"loopcast/SDDCrowdNav-v0": "testbed.env:SDDCrowdNavEnv",
           "loopcast/CircleCrossing-v0": "testbed.env:CircleCrossingEnv"}


def register_envs() -> None:
    """Register the environment ids with gymnasium (idempotent)."""
    import gymnasium as gym

    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)


register_envs()

__all__ = ["ENV_IDS", "RobotLimits", "Scenario", "SyntheticCrowd", "register_envs"]
