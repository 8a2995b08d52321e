"""The headline crossings (deadband default) with the safety filter checking every forecast mode
(``safety_probability_floor=0``): the ablation of the filter's probability floor, which keeps all of a
uniform forecaster's modes (``cv-noise``'s 20 equal ones are all "the most likely") but only the modes
of a peaked one above 0.1 (issue 14: why ``p2t`` is less safe than ``cv-noise`` in the loop)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("safety_jitter_deadband_m", 0.3), ("safety_probability_floor", 0.0)), data, scenes,
                                  episodes, seed)
