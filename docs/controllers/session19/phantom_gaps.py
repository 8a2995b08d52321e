"""Where does the world's gap rule matter? Per annotated video: the gaps (boxes dropped as lost, at most
``max_gap_s`` long) that ``resample`` bridges with a straight line, the fastest such bridge, and how many grid
samples of the replayed tracks (0.1 s, the whole video) change with ``CrowdParams.max_gap_speed_mps`` (15 m/s)
against no speed bound (before session 19).

    python docs/controllers/session19/phantom_gaps.py        # needs LOOPCAST_SDD
"""

from __future__ import annotations

import numpy as np

from forecaster.data.annotations import RAW_FPS, annotated_scenes, load_annotations
from forecaster.data.root import resolve_data_root
from forecaster.data.scales import load_scales
from testbed.world.crowd import CrowdParams, tracks_from_annotations


def main() -> None:
    root = resolve_data_root(None)
    scales, params = load_scales(root), CrowdParams()
    for video in annotated_scenes(root):
        ann, mpp = load_annotations(video, root), scales[video]
        t = ann.frame / RAW_FPS
        _, starts = np.unique(ann.track_id, return_index=True)
        bounds = np.append(starts, len(ann))
        speeds = []
        for s, e in zip(bounds[:-1], bounds[1:]):
            dt = np.diff(t[s:e])
            gap = (dt > 1.5 / RAW_FPS) & (dt <= params.max_gap_s)
            speeds += list(np.linalg.norm(np.diff(ann.center_px[s:e], axis=0), axis=1)[gap] * mpp / dt[gap])
        duration = float(t.max())
        now = tracks_from_annotations(ann, mpp, 0.0, duration, 0.1, params).positions_m
        before = tracks_from_annotations(ann, mpp, 0.0, duration, 0.1, CrowdParams(max_gap_speed_mps=np.inf)).positions_m
        changed = int((~np.isclose(now, before, equal_nan=True)).any(axis=2).sum())
        fastest = max(speeds) if speeds else 0.0
        print(f"{video:14s} bridged gaps {len(speeds):2d}, fastest {fastest:5.1f} m/s, "
              f"over {params.max_gap_speed_mps:g} m/s {sum(v > params.max_gap_speed_mps for v in speeds)}; "
              f"replayed samples changed: {changed}")


if __name__ == "__main__":
    main()
