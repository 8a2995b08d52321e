"""The headline crossings with the MPC cruising at the robot's top speed, ``ref_speed_mps=1.2`` (the default is 1.0):
session 19's check of whether the oracle's timeouts are its cruise speed (README, "Which timeouts could the robot
have avoided?"). Same placement and seeds as scenarios/sdd_crossings.py; today's default slots (20 × 3 through 12
rows per stage) under the variant's one option.

    testbed run docs/controllers/sdd_crossings_ref12.py --episodes 20 --forecaster oracle cv-noise --scene deathCircle_2 \\
        deathCircle_4 gates_4 gates_5 gates_6 gates_7 gates_8 hyang_7 hyang_9 nexus_3 nexus_4 --workers 2 --out runs/dev_ref12
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("ref_speed_mps", 1.2)), data, scenes, episodes, seed)


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
