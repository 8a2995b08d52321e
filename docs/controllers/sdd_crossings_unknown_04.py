"""The headline crossings with the default MPC of session 11: 20 × 3 through 12 rows, the safety filter keeping a
newly seen agent's velocity unknown for 0.4 s, the forecast period (``safety_unknown_for_s=0.4``; before session 11
0.1 s, its first step only): until a forecast can hold the agent, the filter assumes it may move at 5 m/s in any
direction (docs/history/issue13.md, session 11). Pinned, so it runs the same after later default changes. Same placement and seeds
as scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("unknown_01", Path(__file__).with_name("sdd_crossings_unknown_01.py"))
_before = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_before)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _before.with_unknown_for_s(0.4, data, scenes, episodes, seed)
