"""The headline crossings with the default MPC of session 10: 20 × 3 through 12 rows, the safety filter treating a
newly seen agent's velocity as unknown in its first step only (``safety_unknown_for_s=0.1``; 0.4 s, the forecast
period, is the default since session 11). The "before" of session 11's change (docs/history/issue13.md). Same placement and seeds
as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def with_unknown_for_s(unknown_for_s: float, data=None, scenes=None, episodes: int = 14, seed: int = 0):
    """The crossings with the session-10 slots (20 × 3 through 12 rows) and this ``safety_unknown_for_s``."""
    return _variants.with_options((("max_agents", 20), ("stage_rows", 12), ("safety_unknown_for_s", unknown_for_s)),
                                  data, scenes, episodes, seed)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return with_unknown_for_s(0.1, data, scenes, episodes, seed)
