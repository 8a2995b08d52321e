"""The headline crossings with 20 agents × 3 modes in the MPC through 30 rows per stage
(``max_agents=20, stage_rows=30``, disc rows; session 7's default was 10 × 3, a row per slot, disc rows): does
constraining twice the agents at the default NLP size change what the robot does? Same placement and seeds as
scenarios/sdd_crossings.py. Since session 9 the default rows are half-planes, so the disc form is pinned here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 30), ("agent_constraint", "disc")), data, scenes, episodes, seed)
