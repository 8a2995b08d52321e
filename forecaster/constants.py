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
