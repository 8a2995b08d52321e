"""The headline crossings with a 0.3 m deadband on the safety filter's jitter margin
(``safety_jitter_deadband_m=0.3``, the default since it was measured): only jitter above SDD's usual box
wobble widens an agent. Kept so that the run it produced keeps its episode keys."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("no_jitter", Path(__file__).with_name("sdd_crossings_no_jitter.py"))
_variants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_variants)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return _variants.with_options((("safety_jitter_deadband_m", 0.3),), data, scenes, episodes, seed)
