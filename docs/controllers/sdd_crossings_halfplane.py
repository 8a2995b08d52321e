"""The headline crossings with 20 agents × 3 modes in the MPC through 12 half-plane rows per stage
(``max_agents=20, stage_rows=12, agent_constraint='halfplane'``): the convex agent rows of session 9
(docs/controllers/halfplane.md, docs/history/solve_times.md). Same placement and seeds as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)

OPTIONS = (("max_agents", 20), ("stage_rows", 12), ("agent_constraint", "halfplane"))


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options(OPTIONS, data, scenes, episodes, seed)
