"""Robot crossings of real replayed SDD crowds (agents follow the log and cannot yield).

Each episode is anchored on a logged agent: the robot's nominal straight path (1 m/s) crosses the
local dominant flow and reaches that agent's position when the agent is there, so every episode
has an interaction (testbed/runs/encounters.py counts them). Where no crossing fits (a corridor
narrower than the crossing), the slot falls back to a counter-flow or along-flow run; a slot that
fits nowhere is skipped with a warning. Default scenes: the TrajNet *test* videos that have raw
annotations, so forecasters are judged on scenes they were not trained on. Works on any annotated
video of the data root: ``--scene deathCircle_2``.
"""

from __future__ import annotations

import itertools

from testbed import Scenario

HEADLINE_SCENES = ("gates_2", "hyang_8", "little_0", "nexus_5", "quad_0", "quad_1", "quad_2", "quad_3")
DURATION_S = 18.0  # most recordings last 14-73 s: short episodes, many per recording
CROWD_MODE = "replay"
FAMILIES = ("crossing",)           # what each slot tries first ...
FALLBACK = ("counter", "along")    # ... and where the geometry does not allow it


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0, crowd_mode: str = CROWD_MODE,
              families=FAMILIES, fallback=FALLBACK) -> list[Scenario]:
    """``episodes`` slots per scene, seeded per slot (more episodes extend a run: the first ones stay the same)."""
    from testbed.placement import placed_scenarios

    per_scene = [placed_scenarios(scene_id, data, episodes, DURATION_S, tuple(families), tuple(fallback), seed, crowd_mode)
                 for scene_id in scenes or HEADLINE_SCENES]
    # slot-major: a run stopped early has every scene about equally represented
    return [s for row in itertools.zip_longest(*per_scene) for s in row if s is not None]


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
