"""The headline crossings with ``MPCOptions.finish_capped_overrides`` read from ``LOOPCAST_FINISH_OVERRIDES`` (1, the
default since session 22, or 0: session 21's default MPC, which solved on only the capped plans that cut in), so one
file serves the before and the after of docs/controllers/session22/.

    LOOPCAST_FINISH_OVERRIDES=0 testbed run docs/controllers/session22/sdd_crossings_override_finish.py --episodes 20 \\
        --forecaster oracle cv-noise --scene deathCircle_2 deathCircle_4 gates_4 gates_5 gates_6 gates_7 gates_8 \\
        hyang_7 hyang_9 nexus_3 nexus_4 --workers 2 --out runs/dev_before
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

_CROSSINGS = Path(__file__).resolve().parents[3] / "scenarios" / "sdd_crossings.py"
_spec = importlib.util.spec_from_file_location("sdd_crossings", _CROSSINGS)
_crossings = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_crossings)


def finish_overrides() -> bool:
    """Whether this run solves on the capped plans the safety filter would override: ``LOOPCAST_FINISH_OVERRIDES``."""
    text = os.environ.get("LOOPCAST_FINISH_OVERRIDES", "1")  # the file exists to run it on
    if text not in ("0", "1"):
        raise ValueError(f"LOOPCAST_FINISH_OVERRIDES must be 0 or 1, got {text!r}")
    return text == "1"


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    option = (("finish_capped_overrides", finish_overrides()),)
    return [s.with_(controller_options=tuple(s.controller_options) + option)
            for s in _crossings.scenarios(data, scenes, episodes, seed)]


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
