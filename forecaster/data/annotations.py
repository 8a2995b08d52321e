"""Raw SDD ``annotations.txt`` reader (30 fps boxes, all classes) and resampling.

Format, one box per line: ``track_id xmin ymin xmax ymax frame lost occluded generated "label"``.
An agent's position is the box centre (pixels). Boxes with ``lost`` = 1 are dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecaster.constants import FORECAST_DT_S, HISTORY_STEPS, HORIZON_STEPS, RAW_FPS
from forecaster.data.root import require_file, resolve_data_root

LABELS = ("Pedestrian", "Biker", "Skater", "Cart", "Car", "Bus")
FORMAT = 'track_id xmin ymin xmax ymax frame lost occluded generated "label"'
# One forecasting window in raw frames: the first and last of 20 boxes 0.4 s (12 frames) apart.
MIN_TRACK_FRAMES = round((HISTORY_STEPS + HORIZON_STEPS - 1) * FORECAST_DT_S * RAW_FPS)


class AnnotationFormatError(ValueError):
    """A malformed annotations line; the message names the file and line number."""


@dataclass(frozen=True)
class RawAnnotations:
    """All kept boxes of one video, sorted by (track, frame).

    Attributes:
        track_id: int [M]; frame: int [M] (30 fps); center_px: float [M, 2];
        occluded, generated: bool [M]; label: str [M]; path: the source file.
    """

    track_id: np.ndarray
    frame: np.ndarray
    center_px: np.ndarray
    occluded: np.ndarray
    generated: np.ndarray
    label: np.ndarray
    path: str

    def __len__(self) -> int:
        return int(self.track_id.shape[0])

    @property
    def track_ids(self) -> np.ndarray:
        return np.unique(self.track_id)

    def track(self, tid: int) -> tuple[np.ndarray, np.ndarray, str]:
        """(frames [n], centres [n,2] px, label) of one track."""
        sel = self.track_id == tid
        if not sel.any():
            raise KeyError(f"{self.path}: no track {tid}")
        return self.frame[sel], self.center_px[sel], str(self.label[sel][0])


def _diagnose(path: Path, lines: list[str]) -> None:
    for i, line in enumerate(lines, 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 10:
            raise AnnotationFormatError(f"{path}:{i}: {len(parts)} fields, expected 10 ({FORMAT})")
        try:
            [int(p) for p in parts[:9]]
        except ValueError:
            raise AnnotationFormatError(f"{path}:{i}: non-integer field in {parts[:9]}") from None
        lab = parts[9].strip('"')
        if lab not in LABELS:
            raise AnnotationFormatError(f"{path}:{i}: unknown label {parts[9]}, expected one of {LABELS}")


def read_annotations(path: str | Path) -> RawAnnotations:
    """Parse one ``annotations.txt`` (vectorised; ~40k lines well under a second). Errors name the file (and
    line): a malformed line, or a file with no track long enough for one forecasting window."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"annotations file {path} does not exist")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as exc:
        raise AnnotationFormatError(f"{path}: not a text file ({exc})") from None
    try:
        split = [ln.strip().rsplit(None, 1) for ln in lines if ln.strip()]
        nums = np.array(" ".join(s[0] for s in split).split(), dtype=np.int64).reshape(-1, 9)
        labels = np.array([s[1].strip('"') for s in split])
        if nums.shape[0] != len(split) or not np.isin(labels, LABELS).all():
            raise ValueError
    except (ValueError, IndexError):
        _diagnose(path, lines)
        raise AnnotationFormatError(f"{path}: malformed content") from None
    keep = nums[:, 6] == 0
    nums, labels = nums[keep], labels[keep]
    _check_long_enough(path, len(split), nums)
    order = np.lexsort((nums[:, 5], nums[:, 0]))
    nums, labels = nums[order], labels[order]
    center = np.stack([(nums[:, 1] + nums[:, 3]) / 2.0, (nums[:, 2] + nums[:, 4]) / 2.0], axis=1)
    return RawAnnotations(nums[:, 0], nums[:, 5], center, nums[:, 7] == 1, nums[:, 8] == 1, labels, str(path))


def _check_long_enough(path: Path, boxes: int, kept: np.ndarray) -> None:
    """At least one track must span a forecasting window (8 observed + 12 future steps of 0.4 s), else nothing
    downstream (episodes, windows, resampling) can use the file: say so here, naming it."""
    if boxes == 0:
        raise AnnotationFormatError(f"{path}: no boxes (empty file); expected one line per box: {FORMAT}")
    if kept.shape[0] == 0:
        raise AnnotationFormatError(f"{path}: all {boxes} boxes are marked lost; no track to read")
    tids, inv = np.unique(kept[:, 0], return_inverse=True)
    first = np.full(tids.size, np.iinfo(np.int64).max)
    last = np.full(tids.size, np.iinfo(np.int64).min)
    np.minimum.at(first, inv, kept[:, 5])
    np.maximum.at(last, inv, kept[:, 5])
    longest = int((last - first).max())
    if longest < MIN_TRACK_FRAMES:
        raise AnnotationFormatError(
            f"{path}: too short to hold one track: {boxes} boxes, the longest of {tids.size} track(s) spans {longest} frames "
            f"({longest / RAW_FPS:.1f} s); a track must span at least {MIN_TRACK_FRAMES} frames "
            f"({MIN_TRACK_FRAMES / RAW_FPS:.1f} s: {HISTORY_STEPS} observed + {HORIZON_STEPS} future steps of {FORECAST_DT_S} s)")


def annotations_path(scene_id: str, data: str | Path | None = None) -> Path:
    root = resolve_data_root(data)
    return require_file(root / "annotations" / scene_id / "annotations.txt", f"raw annotations of {scene_id}")


def load_annotations(scene_id: str, data: str | Path | None = None) -> RawAnnotations:
    return read_annotations(annotations_path(scene_id, data))


def annotated_scenes(data: str | Path | None = None) -> list[str]:
    root = resolve_data_root(data)
    return sorted(p.parent.name for p in (root / "annotations").glob("*/annotations.txt"))


@dataclass(frozen=True)
class ResampledTracks:
    """Tracks on a common time grid ``t = t0 + i * dt_s`` (seconds from frame 0).

    Attributes:
        times_s: float [T]; positions_px: float [A, T, 2], NaN where the agent is absent;
        track_id: int [A]; label: str [A]; dt_s: the grid step.
    """

    times_s: np.ndarray
    positions_px: np.ndarray
    track_id: np.ndarray
    label: np.ndarray
    dt_s: float

    @property
    def present(self) -> np.ndarray:
        return np.isfinite(self.positions_px[..., 0])


def resample(ann: RawAnnotations, dt_s: float, t_start_s: float = 0.0, t_end_s: float | None = None,
             max_gap_s: float = 1.0, max_gap_speed_px_s: float = math.inf) -> ResampledTracks:
    """Linearly interpolate every track onto a ``dt_s`` grid. A gap (frames dropped as lost) longer than
    ``max_gap_s``, or one the straight bridge would cross faster than ``max_gap_speed_px_s``, stays NaN (a jump
    between two consecutive boxes is left as it is: that is the log's own motion, not a bridge of ours): the
    annotation tool sometimes moves a lost box across the image (gates_4's biker 34: 0.73 s lost, reappearing
    44 m away), and bridging that gap would replay a phantom at 60 m/s."""
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    t_all = ann.frame / RAW_FPS
    if t_end_s is None:
        t_end_s = float(t_all.max())
    times = t_start_s + dt_s * np.arange(int(np.floor((t_end_s - t_start_s) / dt_s + 1e-9)) + 1)
    tids, starts = np.unique(ann.track_id, return_index=True)
    bounds = np.append(starts, len(ann))
    out = np.full((tids.size, times.size, 2), np.nan)
    for a in range(tids.size):
        s, e = bounds[a], bounds[a + 1]
        tt, xy = t_all[s:e], ann.center_px[s:e]
        inside = (times >= tt[0] - 1e-9) & (times <= tt[-1] + 1e-9)
        if not inside.any():
            continue
        tq = times[inside]
        out[a, inside, 0] = np.interp(tq, tt, xy[:, 0])
        out[a, inside, 1] = np.interp(tq, tt, xy[:, 1])
        if e - s > 1:
            idx = np.clip(np.searchsorted(tt, tq), 1, e - s - 1)
            span = tt[idx] - tt[idx - 1]
            jump = np.linalg.norm(xy[idx] - xy[idx - 1], axis=1)
            bridged = span > 1.5 / RAW_FPS  # boxes dropped in between (consecutive boxes are the log's own motion)
            gap = (span > max_gap_s) | (bridged & (jump > max_gap_speed_px_s * span))
            sub = out[a, inside]
            sub[gap] = np.nan
            out[a, inside] = sub
    return ResampledTracks(times, out, tids, ann.label[starts], dt_s)
