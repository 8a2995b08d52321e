"""The headline crossings with the MPC's slots filled by ``mode_selection='cover'`` (``slots.covering_modes``: the
modes that span each agent's forecast, weighted by the probability nearest them) instead of the most probable
ones: session 10's experiment (docs/p2t_classes/README.md, "Session 10"). Same placement and seeds as
scenarios/sdd_crossings.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)

OPTIONS = (("mode_selection", "cover"),)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options(OPTIONS, data, scenes, episodes, seed)
