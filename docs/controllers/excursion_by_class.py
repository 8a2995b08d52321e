"""Sub-sample excursion per agent class: the distance of each 0.1 s annotated position from the chord
between the 0.4 s samples around it, i.e. what even a perfect 0.4 s forecast cannot show; and the safety
filter's jitter (the largest |p(k) - 2p(k-1) + p(k-2)| over a trailing 2 s window) per class.

Usage: LOOPCAST_SDD=../shared/sdd python docs/controllers/excursion_by_class.py [VIDEO ...]
(default: the annotated videos that are not TrajNet test videos).
"""
import os
import sys
from pathlib import Path

import numpy as np

from forecaster.data.annotations import load_annotations, resample
from forecaster.data.scales import meters_per_pixel

root = Path(os.environ.get("LOOPCAST_SDD", "../shared/sdd"))
TEST = {"gates_2", "hyang_8", "little_0", "nexus_5", "quad_0", "quad_1", "quad_2", "quad_3"}
videos = sys.argv[1:] or sorted(p.name for p in (root / "annotations").iterdir() if p.name not in TEST)
per_class: dict[str, list[np.ndarray]] = {}
jitter: dict[str, list[np.ndarray]] = {}
for video in videos:
    tracks = resample(load_annotations(video, root), 0.1)
    xy = tracks.positions_px * meters_per_pixel(root, video)
    d2 = np.linalg.norm(xy[:, 2:] - 2 * xy[:, 1:-1] + xy[:, :-2], axis=-1)
    window = np.lib.stride_tricks.sliding_window_view(np.where(np.isfinite(d2), d2, -1.0), 20, axis=1).max(axis=-1)
    for label in np.unique(tracks.label):
        w = window[tracks.label == label].ravel()
        jitter.setdefault(label, []).append(w[w >= 0])
    k0 = np.arange(0, xy.shape[1] - 4, 4)
    a, b = xy[:, k0], xy[:, k0 + 4]
    for j in (1, 2, 3):
        d = np.linalg.norm(xy[:, k0 + j] - (a + (b - a) * j / 4), axis=-1)  # [agents, samples]
        for label in np.unique(tracks.label):
            per_class.setdefault(label, []).append(d[tracks.label == label].ravel())
print("videos:", " ".join(videos))
for label, parts in per_class.items():
    d = np.concatenate(parts)
    d = d[np.isfinite(d)]
    q = np.percentile(d, [50, 95, 99, 99.9])
    print(f"{label:11s} n={d.size:7d} p50 {q[0]:.3f} p95 {q[1]:.3f} p99 {q[2]:.3f} p99.9 {q[3]:.3f} max {d.max():.2f} m")
print("jitter (largest second difference over 2 s):")
for label, parts in jitter.items():
    d = np.concatenate(parts)
    q = np.percentile(d, [50, 90, 99])
    print(f"{label:11s} n={d.size:7d} p50 {q[0]:.3f} p90 {q[1]:.3f} p99 {q[2]:.3f} m")
