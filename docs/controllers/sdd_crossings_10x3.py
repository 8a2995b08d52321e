"""The headline crossings with the MPC of before session 10: 10 agents × 3 modes, a disc row per slot
(``max_agents=10, stage_rows=0``), the baseline of session 10's switch to 20 × 3 through 12 rows per stage
(docs/history/solve_times.md, session 10). Same placement and seeds as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((), data, scenes, episodes, seed)
