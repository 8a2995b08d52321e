"""Circle crossing (CrowdNav-style) on an empty synthetic plaza: the embedded default, no data needed.

Six social-force pedestrians start on a 4 m circle and walk to the opposite side; the robot
crosses the circle through its centre. Run: ``python scenarios/circle_crossing.py``.
"""

from __future__ import annotations

import math

from testbed import Scenario, SyntheticCrowd

PLAZA_M = 14.0
CENTRE = PLAZA_M / 2


def scenarios(episodes: int = 12, seed: int = 0):
    """``episodes`` seeded circle crossings (seed changes the pedestrians' angles and speeds)."""
    for i in range(episodes):
        yield Scenario(
            name=f"circle_{i:03d}",
            scene_id="synthetic",
            agent_source="synthetic",
            duration_s=20.0,
            robot_start=(CENTRE, CENTRE + 4.5, -math.pi / 2),
            goal=(CENTRE, CENTRE - 4.5),
            crowd_mode="reactive",
            seed=seed + i,
            synthetic=SyntheticCrowd(layout="circle", num_agents=6, radius_m=4.0, plaza_size_m=PLAZA_M),
        )


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
