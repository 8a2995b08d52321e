"""The reactive crowd of scenarios/sdd_reactive.py with session 17's safety filter: "towards" counted from 90°, no
margin (``safety_towards_margin_deg=0``; the default is 10°). Session 19 asks whether the margin's cost in non-fault
contacts under p2t (session 18's headline, replayed crowd) stands when agents can yield.

    testbed run docs/controllers/sdd_reactive_margin0.py --episodes 10 --forecaster p2t --scene deathCircle_2 \\
        deathCircle_4 gates_4 gates_5 gates_6 gates_7 gates_8 hyang_7 hyang_9 nexus_3 nexus_4 --workers 2 --out runs/dev_reactive_margin0
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("sdd_reactive", Path(__file__).resolve().parents[2] / "scenarios" / "sdd_reactive.py")
_reactive = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_reactive)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return [s.with_(controller_options=tuple(s.controller_options) + (("safety_towards_margin_deg", 0.0),))
            for s in _reactive.scenarios(data, scenes, episodes, seed)]


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
