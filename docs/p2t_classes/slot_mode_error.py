"""How far the truth is from the nearest of the modes the MPC plans against (README, session 10).

A run record keeps, per issued forecast row, the 3 most probable modes: what the default MPC's slots hold
(``max_modes`` 3, ``mode_selection='probable'``). For each row and lead time this takes the distance from the
agent's logged position to the nearest of those modes, and prints its mean and 90th percentile per agent class,
over the rows both runs have (the same episode, forecast step and agent: replayed agents are the same in both, so
the two forecasters are scored on the very same futures).

    python docs/p2t_classes/slot_mode_error.py RUN_A RUN_B
"""

import sys
from collections import defaultdict

import numpy as np

from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from testbed.runs.results import read_records

LEADS = (1, 3, 5, 8, 12)  # forecast steps shown (0.4 s each)


def nearest_mode_errors(run: str) -> dict[tuple, tuple[str, np.ndarray]]:
    """(scenario, forecast step, agent id) -> (class, [12] distance in m from the truth to the nearest recorded
    mode, NaN past the record's end)."""
    out: dict[tuple, tuple[str, np.ndarray]] = {}
    for rec in read_records(run):
        if rec.status != "ok":
            continue
        ar = np.load(f"{rec.run_dir}/{rec.arrays_file}")
        stride = int(round(FORECAST_DT_S / rec.dt_s))
        xy, col = ar["agent_xy"], {int(a): j for j, a in enumerate(ar["agent_ids"])}
        offsets = np.concatenate([[0], np.cumsum(ar["fc_rows"])])
        for f, step in enumerate(ar["fc_step"]):
            steps = int(step) + stride * np.arange(1, HORIZON_STEPS + 1)
            seen = steps < len(xy)
            rows = slice(offsets[f], offsets[f + 1])
            for aid, modes in zip(ar["fc_ids"][rows], ar["fc_traj"][rows]):
                j = col[int(aid)]
                err = np.full(HORIZON_STEPS, np.nan)
                err[seen] = np.linalg.norm(modes[:, seen] - xy[steps[seen], j][None], axis=-1).min(axis=0)
                out[(rec.meta["scenario"]["name"], int(step), int(aid))] = (str(ar["agent_classes"][j]), err)
    return out


def _cells(err: np.ndarray) -> str:
    idx = [h - 1 for h in LEADS]
    both = np.isfinite(err[:, idx])
    mean = " / ".join(f"{np.mean(err[both[:, i], h]):.2f}" for i, h in enumerate(idx))
    p90 = " / ".join(f"{np.quantile(err[both[:, i], h], 0.9):.2f}" for i, h in enumerate(idx))
    return f"{mean} | {p90}"


if __name__ == "__main__":
    a, b = nearest_mode_errors(sys.argv[1]), nearest_mode_errors(sys.argv[2])
    shared = sorted(set(a) & set(b))
    by_class: dict[str, list[tuple]] = defaultdict(list)
    for key in shared:
        by_class[a[key][0]].append(key)
    leads = ", ".join(f"{0.4 * h:.1f}" for h in LEADS)
    print(f"{len(shared)} shared rows ({len(a)} in {sys.argv[1]}, {len(b)} in {sys.argv[2]})")
    print(f"| class | rows | run | mean at {leads} s | p90 |")
    print("|---|---|---|---|---|")
    for cls, keys in sorted(by_class.items()):
        for name, run in ((sys.argv[1], a), (sys.argv[2], b)):
            print(f"| {cls} | {len(keys)} | {name} | {_cells(np.array([run[k][1] for k in keys]))} |")
