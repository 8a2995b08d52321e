"""The SDD crossings of sdd_crossings.py with a *reactive* crowd: agents follow their log until
the robot comes near, then a social-force term lets them yield, and they rejoin their log when clear.
The counterfactual no log-replay benchmark offers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("sdd_crossings", Path(__file__).with_name("sdd_crossings.py"))
_crossings = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_crossings)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _crossings.scenarios(data=data, scenes=scenes, episodes=episodes, seed=seed, crowd_mode="reactive")


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
