"""Robot crossings of real replayed SDD crowds (agents follow the log and cannot yield).

For each video, robot start/goal pairs on walkable ground cut across the dominant pedestrian
flow at several start times of the recording. Default scenes: the TrajNet *test* videos that
have raw annotations, so forecasters are judged on scenes they were not trained on.
Works on any annotated video of the data root: ``--scene deathCircle_2``.
"""

from __future__ import annotations

from testbed import Scenario

HEADLINE_SCENES = ("gates_2", "hyang_8", "little_0", "nexus_5", "quad_0", "quad_1", "quad_2", "quad_3")
DURATION_S = 18.0  # most recordings last 14-73 s: short crossings, many per recording
CROWD_MODE = "replay"


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0, crowd_mode: str = CROWD_MODE):
    """``episodes`` crossings per scene, spread over 3 start times, seeded."""
    from testbed.placement import crossings
    from testbed.world.scene import load_scene

    for scene_id in scenes or HEADLINE_SCENES:
        scene = load_scene(scene_id, data)
        for j, c in enumerate(crossings(scene, scene_id, data, n=episodes, duration_s=DURATION_S, seed=seed)):
            yield Scenario(
                name=f"{scene_id}_{j:03d}",
                scene_id=scene_id,
                agent_source="annotations",
                start_s=c.start_s,
                duration_s=c.duration_s,
                robot_start=c.start,
                goal=c.goal,
                crowd_mode=crowd_mode,
                seed=seed + j,
            )


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
