"""The numbers every part of loopcast shares (DESIGN.md, "Units, frames, time"), defined once.

History and horizon are counted in forecasting steps of ``FORECAST_DT_S``; SDD's raw
annotations are ``RAW_FPS`` frames per second.
"""

from __future__ import annotations

HISTORY_STEPS = 8          # observed positions per agent, the current one included (3.2 s)
HORIZON_STEPS = 12         # predicted positions per mode (4.8 s)
FORECAST_DT_S = 0.4        # seconds between forecasting steps (every 12th raw frame)
RAW_FPS = 30.0             # SDD raw annotation frame rate
BENCHMARK_K = 20           # modes of the TrajNet benchmark (minADE_20 / minFDE_20)
HORIZON_S = HORIZON_STEPS * FORECAST_DT_S   # 4.8 s


def horizon_steps_at(dt_s: float) -> int:
    """Steps of ``dt_s`` in the 4.8 s horizon. Only an oracle may use a step other than ``FORECAST_DT_S``, and only
    one that divides it (so its every ``FORECAST_DT_S / dt_s``-th step is a forecasting step); ValueError otherwise."""
    ratio = FORECAST_DT_S / float(dt_s)
    if not (dt_s > 0 and abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1):
        raise ValueError(f"a forecast step of {dt_s} s does not divide the forecasting step {FORECAST_DT_S} s")
    return int(round(HORIZON_S / dt_s))
