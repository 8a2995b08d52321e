"""The headline crossings with today's default MPC and its NLP compiled to C (``jit=True``): the check that the
compiled solver changes no episode (docs/history/solve_times.md, session 11). Same placement and seeds as
scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("jit", True)), data, scenes, episodes, seed)
