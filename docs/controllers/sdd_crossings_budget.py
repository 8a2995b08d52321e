"""The headline crossings with a chosen FATROP iteration budget (``MPCOptions.iteration_budget``; 0 solves to
convergence, up to ``max_iter`` = 100, as the MPC did until session 20). Session 20 ran the budget alone on the
non-test videos and once on the headline (docs/controllers/session20/: not adopted then); since session 21 the
default is 15 with ``finish_capped_cuts`` (docs/controllers/session21/), so ``LOOPCAST_ITERATION_BUDGET=0`` now runs
the converged MPC of sessions 14-20. The budget is read from ``LOOPCAST_ITERATION_BUDGET`` (default 15, as the default
MPC), so one file serves each budget tried.

    LOOPCAST_ITERATION_BUDGET=0 testbed run docs/controllers/sdd_crossings_budget.py --episodes 20 --forecaster \\
        oracle cv-noise oracle-dense --scene deathCircle_2 deathCircle_4 gates_4 gates_5 gates_6 gates_7 gates_8 \\
        hyang_7 hyang_9 nexus_3 nexus_4 --workers 2 --out runs/dev_converged
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

_spec = importlib.util.spec_from_file_location("sdd_crossings", Path(__file__).resolve().parents[2] / "scenarios" / "sdd_crossings.py")
_crossings = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_crossings)


def budget() -> int:
    """The iteration budget this run uses: ``LOOPCAST_ITERATION_BUDGET``, default 15."""
    text = os.environ.get("LOOPCAST_ITERATION_BUDGET", "15")
    if not text.isdigit():
        raise ValueError(f"LOOPCAST_ITERATION_BUDGET must be a whole number of iterations, got {text!r}")
    return int(text)


def scenarios(data=None, scenes=None, episodes: int = 14, seed: int = 0):
    return [s.with_(controller_options=tuple(s.controller_options) + (("iteration_budget", budget()),))
            for s in _crossings.scenarios(data, scenes, episodes, seed)]


if __name__ == "__main__":
    from testbed.cli import run_scenario_file

    run_scenario_file(__file__)
