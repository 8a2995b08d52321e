"""The headline crossings with 5 modes per agent in the MPC's slots (``max_modes=5``, default 3): does
``p2t`` lose to ``cv-noise`` because the NLP sees only its 3 most likely modes (~45 % of its mass)?"""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("max_modes", 5),), data, scenes, episodes, seed)
