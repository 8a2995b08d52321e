"""Counter-flow and along-flow runs in replayed SDD crowds: the robot walks against, then with, a
logged agent's heading (in a corridor: along it), meeting that agent half-way; falls back to a
crossing where neither fits. The same placement as sdd_crossings.py (testbed/placement.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("sdd_crossings", Path(__file__).with_name("sdd_crossings.py"))
_crossings = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_crossings)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0, crowd_mode: str = "replay"):
    return _crossings.scenarios(data=data, scenes=scenes, episodes=episodes, seed=seed, crowd_mode=crowd_mode,
                                families=("counter", "along"), fallback=("crossing",))


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
