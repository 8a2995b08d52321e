"""The headline crossings with today's default MPC plus ``brake_start=True``: each warm-started step starts from the
better of the shifted plan and a braking guess, by the objective with least slacks (README, "Session 13": the
shifted plan holds the solver in the homotopy where the robot races an agent walking its way instead of letting
it pass). Same placement and seeds as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("brake_start", True)), data, scenes, episodes, seed)
