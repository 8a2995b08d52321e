"""TrajNet-format windows of every agent class, cut from the raw SDD annotations (issue 14).

A window is 20 consecutive boxes of one track at the TrajNet step (12 raw frames = 0.4 s; 8
observed + 12 future), box centres in reference-image pixels, no lost box; windows of one track
do not overlap (``--stride`` steps between window starts: 20 by default; training sets use fewer, so
windows overlap). ``python -m forecaster.data.class_windows --videos gates_8 --out DIR`` writes one
TrajNet CSV per class (``DIR/<class>.csv``, with the class in the ``label`` column, readable by
``forecaster eval --csv``). Build evaluation sets only from validation videos and training windows only
from train videos.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from forecaster.data.annotations import LABELS, load_annotations
from forecaster.data.trajnet import CSV_COLUMNS, FRAME_STEP, LABEL_COLUMN, WINDOW


def class_windows(scene_id: str, data: str | Path | None = None, stride: int = WINDOW) -> dict[str, list[tuple[int, np.ndarray, np.ndarray]]]:
    """{class: [(track id, frames [20], xy px [20, 2])]} for one video; ``stride`` windows between starts (in steps)."""
    ann = load_annotations(scene_id, data)
    out: dict[str, list] = {lab: [] for lab in LABELS}
    tids, starts = np.unique(ann.track_id, return_index=True)
    bounds = np.append(starts, len(ann.track_id))
    for a, tid in enumerate(tids):
        f, xy = ann.frame[bounds[a]:bounds[a + 1]], ann.center_px[bounds[a]:bounds[a + 1]]
        lookup = dict(zip(f.tolist(), range(len(f))))
        t = int(f[0])
        while t + (WINDOW - 1) * FRAME_STEP <= int(f[-1]):
            frames = t + FRAME_STEP * np.arange(WINDOW)
            idx = [lookup.get(int(x)) for x in frames]
            if all(i is not None for i in idx):
                out[str(ann.label[bounds[a]])].append((int(tid), frames, xy[idx]))
                t += stride * FRAME_STEP
            else:
                t += FRAME_STEP
    return out


def write_class_csvs(videos: list[str], out_dir: str | Path, data: str | Path | None = None,
                     stride: int = WINDOW) -> dict[str, int]:
    """One TrajNet CSV per class with windows from ``videos``; returns {class: windows}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    per: dict[str, list] = {lab: [] for lab in LABELS}
    for v in videos:
        for lab, ws in class_windows(v, data, stride).items():
            per[lab] += [(v, *w) for w in ws]
    counts = {}
    for lab, ws in per.items():
        counts[lab] = len(ws)
        if not ws:
            continue
        with open(out_dir / f"{lab.lower()}.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow((*CSV_COLUMNS, LABEL_COLUMN))
            for meta, (video, tid, frames, xy) in enumerate(ws):
                for fr, (x, y) in zip(frames, xy):
                    w.writerow([meta, video, tid, int(fr), f"{x:.2f}", f"{y:.2f}", lab])
    return counts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m forecaster.data.class_windows", description=__doc__.splitlines()[0])
    p.add_argument("--videos", nargs="+", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=None)
    p.add_argument("--stride", type=int, default=WINDOW, help="steps between window starts (20: no overlap)")
    a = p.parse_args(argv)
    if a.stride < 1:
        p.error(f"--stride must be >= 1, got {a.stride}")
    print(write_class_csvs(a.videos, a.out, a.data, a.stride), file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
