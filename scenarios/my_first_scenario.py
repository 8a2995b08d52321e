"""A worked example to copy: one robot crossing of quad_0 at a hand-picked start and goal.

1. Copy this file, 2. change the scene, times, start and goal, 3. run
``testbed run scenarios/my_file.py --forecaster cv cv-noise my_pkg.my_mod:MyForecaster``.
Coordinates are metres in the scene's image frame (pixel * metres-per-pixel; x right, y down).
"""

from __future__ import annotations

import math

from testbed import Scenario


def scenarios(seed: int = 0):
    # quad_0 is 1983 x 1088 px at 0.0436 m/px (86 x 47 m). Cross the open north side of the quad, left to right.
    for i, start_s in enumerate((0.0, 3.5)):  # two start times in the 16.9 s recording
        yield Scenario(
            name=f"quad0_cross_{i}",
            scene_id="quad_0",
            start_s=start_s,
            duration_s=13.0,
            robot_start=(30.0, 12.0, 0.0),   # x, y (m), heading (rad): facing +x
            goal=(42.0, 12.0),
            crowd_mode="replay",             # or "reactive"
            seed=seed + i,
            controller="mpc",
            controller_options=(),           # e.g. (("horizon_steps", 15),)
        )


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
