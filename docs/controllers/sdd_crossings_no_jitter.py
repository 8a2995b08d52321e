"""The headline crossings with the safety filter's jitter margin switched off (``safety_max_jitter_m=0``):
the ablation of issue 13's jitter rule. Same placement and seeds as scenarios/sdd_crossings.py;
``with_options`` serves the other controller variants of docs/controllers/.

Every variant was measured against the MPC of before session 10 (10 agents × 3 modes, a disc row per slot), so
``with_options`` pins those slots (``SESSION9_SLOTS``) under the variant's own options: each file still runs what
its documented numbers came from. A variant that sets ``max_agents`` or ``stage_rows`` itself overrides them."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("sdd_crossings", Path(__file__).resolve().parents[2] / "scenarios" / "sdd_crossings.py")
_crossings = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_crossings)


SESSION9_SLOTS = (("max_agents", 10), ("stage_rows", 0))


def with_options(options: tuple, data=None, scenes=None, episodes: int = 14, seed: int = 0):
    """The headline crossings, each with the session-9 slots and then these controller options (later wins)."""
    return [s.with_(controller_options=SESSION9_SLOTS + tuple(options))
            for s in _crossings.scenarios(data, scenes, episodes, seed)]


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return with_options((("safety_max_jitter_m", 0.0),), data, scenes, episodes, seed)


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
