"""The MPC's solve time per step in real SDD crossings, the default real-time MPC (``iteration_budget`` 15 with
``finish_capped_cuts``) against solving to convergence (budget 0, the default until session 20), interleaved episode
by episode in one process so a change of the machine's speed hits both alike. Prints one JSON line per budget: the
p50 / p95 / p99 / max of the per-step solve time (every solver call of a step together, as ``stats['solve_times_ms']``)
and the step counts behind it (capped, finished, braked for an infeasible plan, second solves from the braking guess).

    python docs/controllers/session21/loop_times.py cv-noise deathCircle_2_001_crossing gates_4_005_crossing ...

The bench (``testbed bench --mpc``) times the MPC in a synthetic crowd; this is the same figure in the crossings the
testbed runs. Needs LOOPCAST_SDD; runs the crossings of scenarios/sdd_crossings.py by name (use non-test videos).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario

BUDGETS = (0, 15)
COUNTS = ("steps", "capped", "finished", "infeasible", "brake_solves")


def main(forecaster: str, names: list[str]) -> None:
    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    data = str(resolve_data_root(None))
    times: dict[int, list[float]] = {b: [] for b in BUDGETS}
    counts = {b: dict.fromkeys(COUNTS, 0) for b in BUDGETS}
    for name in names:
        scenario = placed_scenario("scenarios/sdd_crossings.py", name, data)
        for budget in BUDGETS:
            options = dict(scenario.controller_options) | {"iteration_budget": budget}
            controller = plugins.controller("mpc", tuple(options.items()))
            run_episode(scenario, plugins.forecaster(forecaster), controller, data=data)
            stats = controller.stats
            times[budget] += stats["solve_times_ms"]
            for key in COUNTS:
                counts[budget][key] += stats[key]
    for budget in BUDGETS:
        ms = np.asarray(times[budget])
        p50, p95, p99, top = np.percentile(ms, [50, 95, 99, 100])
        print(json.dumps({"forecaster": forecaster, "crossings": len(names), "iteration_budget": budget,
                          "p50_ms": round(p50, 2), "p95_ms": round(p95, 2), "p99_ms": round(p99, 2),
                          "max_ms": round(top, 1), **counts[budget]}))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
