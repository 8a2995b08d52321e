"""How far the truth is from the nearest of the modes the MPC plans against (docs/history/issue13.md, session 10).

A run record keeps, per issued forecast row, the 3 most probable modes: what the default MPC's slots hold
(``max_modes`` 3, ``mode_selection='probable'``). For each row and lead time this takes the distance from the
agent's logged position to the nearest of those modes, and prints its mean and 90th percentile per agent class,
over the rows both runs have (the same episode, forecast step and agent: replayed agents are the same in both, so
the two forecasters are scored on the very same futures).

    python docs/p2t_classes/slot_mode_error.py RUN_A RUN_B [FORECASTER_A FORECASTER_B]   # one run dir twice is fine
"""

import sys
from collections import defaultdict

import numpy as np

from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from testbed.runs.results import read_records

LEADS = (1, 3, 5, 8, 12)  # forecast steps shown (0.4 s each)


def nearest_mode_errors(run: str, forecaster: str | None = None) -> dict[tuple, tuple[str, np.ndarray]]:
    """(scenario, forecast step, agent id) -> (class, [12] distance in m from the truth to the nearest recorded
    mode, NaN past the record's end), for one forecaster's records (None: the run's only one)."""
    out: dict[tuple, tuple[str, np.ndarray]] = {}
    records = [r for r in read_records(run) if r.status == "ok"]
    names = {r.meta["forecaster"] for r in records}
    if forecaster is None and len(names) > 1:
        raise SystemExit(f"{run} holds {sorted(names)}: name the forecaster of each run")
    for rec in records:
        if forecaster is not None and rec.meta["forecaster"] != forecaster:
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
    """Mean and p90 at the ``LEADS`` over the rows whose truth reaches that lead ('-' where none does)."""
    means, p90s = [], []
    for h in (h - 1 for h in LEADS):
        col = err[np.isfinite(err[:, h]), h]
        means.append(f"{col.mean():.2f}" if col.size else "-")
        p90s.append(f"{np.quantile(col, 0.9):.2f}" if col.size else "-")
    return f"{' / '.join(means)} | {' / '.join(p90s)}"


if __name__ == "__main__":
    names = sys.argv[3:5] if len(sys.argv) > 4 else (None, None)
    a, b = nearest_mode_errors(sys.argv[1], names[0]), nearest_mode_errors(sys.argv[2], names[1])
    shared = sorted(set(a) & set(b))
    by_class: dict[str, list[tuple]] = defaultdict(list)
    for key in shared:
        by_class[a[key][0]].append(key)
    leads = ", ".join(f"{0.4 * h:.1f}" for h in LEADS)
    print(f"{len(shared)} shared rows ({len(a)} in {sys.argv[1]}, {len(b)} in {sys.argv[2]})")
    print(f"| class | rows | run | mean at {leads} s | p90 |")
    print("|---|---|---|---|---|")
    for cls, keys in sorted(by_class.items()):
        for name, run in ((names[0] or sys.argv[1], a), (names[1] or sys.argv[2], b)):
            print(f"| {cls} | {len(keys)} | {name} | {_cells(np.array([run[k][1] for k in keys]))} |")
