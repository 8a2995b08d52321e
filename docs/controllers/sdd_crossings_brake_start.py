"""The headline crossings with ``brake_start=True`` pinned on top of session 12's default. Session 13 ran it when
``brake_start`` picked one warm start by merit before a single solve (commit ecbad0d); since session 14 the option
solves the braking guess as well where the shifted plan's solve ends above its merit, and it is the default, so this
file now gives the default's episodes (docs/history/issue13.md, "Session 14"). Same placement and seeds as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("brake_start", True)), data, scenes, episodes, seed)
