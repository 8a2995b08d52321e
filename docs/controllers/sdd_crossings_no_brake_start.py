"""The headline crossings with the MPC of sessions 12-13: today's default with ``brake_start=False``, the shifted plan
as the only warm start (docs/history/issue13.md, "Session 14"). Same placement and seeds as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("brake_start", False)), data, scenes, episodes, seed)
