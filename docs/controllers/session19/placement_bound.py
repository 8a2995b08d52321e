"""Would the lost-box speed bound change where the crossings go? ``testbed/placement.py`` resamples the raw
annotations at 0.4 s without ``max_gap_speed_px_s``. This places the 125 headline-length slots on each video twice,
as it is and with the world's bound (``CrowdParams.max_gap_speed_mps``, converted with the video's scale), and counts
the crossings whose start time, start pose or goal differ.

    python docs/controllers/session19/placement_bound.py gates_4 deathCircle_2      # needs LOOPCAST_SDD
"""

from __future__ import annotations

import sys

import numpy as np

import testbed.placement as placement
from forecaster.data.root import resolve_data_root
from forecaster.data.scales import load_scales
from testbed.scenario.loader import load_scenarios
from testbed.world.crowd import CrowdParams


def placed(scene: str, data: str) -> dict:
    return {s.name: (s.start_s, tuple(np.round(s.robot_start, 6)), tuple(np.round(s.goal, 6)))
            for s in load_scenarios("scenarios/sdd_crossings.py", data=data, scenes=[scene], episodes=125)}


def main() -> None:
    root = resolve_data_root(None)
    scales, plain = load_scales(root), placement.resample
    total = changed = 0
    for scene in sys.argv[1:]:
        before = placed(scene, str(root))
        bound = CrowdParams().max_gap_speed_mps / scales[scene]
        placement.resample = lambda ann, dt, *a, **k: plain(ann, dt, *a, **k, max_gap_speed_px_s=bound)
        try:
            after = placed(scene, str(root))
        finally:
            placement.resample = plain
        n = sum(before[k] != after.get(k) for k in before)
        print(f"{scene}: {n} of {len(before)} crossings placed differently")
        total, changed = total + len(before), changed + n
    print(f"in all: {changed} of {total}")


if __name__ == "__main__":
    main()
