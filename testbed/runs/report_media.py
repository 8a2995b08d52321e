"""Videos and thumbnails of a run's episodes for the HTML report: rendered from the records (no
re-simulation), cached in the run folder by episode key + record digest, so a rerun of the report
renders nothing it rendered before and a changed episode is rendered again.

Which episodes get a video: the ``n`` worst of each forecaster (at-fault contacts first, then any
contact, then timeouts, then the smallest surface distance: near misses) and, for each of those,
the same episode key (scenario, controller, seed) under every other forecaster, so the page shows
the same situation side by side. Every other episode gets a thumbnail at its closest approach.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from testbed.render import RenderConfig, record_frames, scene_of_record
from testbed.runs.metrics import METRICS
from testbed.runs.record import EpisodeRecord, load_arrays
from testbed.video import video_suffix, write_video

RENDER_VERSION = "2"  # bump when frames change, so cached videos are rendered again
VIDEO_CONFIG = RenderConfig(max_side_px=540, legend=True)
THUMB_CONFIG = RenderConfig(max_side_px=200, hud=False, legend=False)
VIDEOS_DIR, THUMBS_DIR = "videos", "thumbs"
OUTCOMES = ("at-fault contact", "contact", "timeout", "success", "failed")  # worst first


def metric_value(name: str, rec: EpisodeRecord) -> float | None:
    """A registered per-episode metric by name (None: not registered, e.g. ``avoidable_at_fault`` before issue 13)."""
    m = METRICS.get(name)
    if m is None or not rec.ok:
        return None
    try:
        return float(m(rec))
    except FileNotFoundError:  # a metric that needs the arrays of a record without them
        return None


def outcome(rec: EpisodeRecord) -> str:
    """One word for the episode, from the registered metrics (one of ``OUTCOMES``)."""
    if not rec.ok:
        return "failed"
    if metric_value("at_fault", rec):
        return "at-fault contact"
    if metric_value("collision", rec):
        return "contact"
    return "success" if metric_value("success", rec) else "timeout"


def severity(rec: EpisodeRecord) -> tuple[int, float]:
    """Sort key, worst first: outcome, then the smallest surface distance to an agent."""
    d = metric_value("min_distance_m", rec)
    return OUTCOMES.index(outcome(rec)), d if d is not None and math.isfinite(d) else math.inf


def situation(rec: EpisodeRecord) -> str:
    """The episode key without the forecaster: the same situation under every forecaster."""
    parts = rec.key.split("/")
    return "/".join(parts[:2] + parts[3:]) if len(parts) >= 5 else rec.key


def select_videos(records: list[EpisodeRecord], n: int) -> list[list[EpisodeRecord]]:
    """Groups of records to show side by side (one per situation, worst situation first): the ``n`` worst
    ok episodes of each forecaster, each with the same situation under the other forecasters."""
    if n <= 0:
        return []
    ok = [r for r in records if r.ok and r.arrays_file]
    by_fc: dict[str, list[EpisodeRecord]] = {}
    for r in sorted(ok, key=severity):
        by_fc.setdefault(r.meta.get("forecaster", "?"), []).append(r)
    picked = sorted((r for recs in by_fc.values() for r in recs[:n]), key=severity)
    order = list(by_fc)
    groups: dict[str, list[EpisodeRecord]] = {}
    for r in picked:
        groups.setdefault(situation(r), [])
    for r in ok:
        if situation(r) in groups:
            groups[situation(r)].append(r)
    return [sorted(g, key=lambda r: order.index(r.meta.get("forecaster", "?"))) for g in groups.values()]


def record_digest(rec: EpisodeRecord, config: RenderConfig, codec: str = "") -> str:
    """What a rendering depends on: the record's JSON line, the frame settings and the codec."""
    payload = json.dumps(rec.to_json(), sort_keys=True) + repr(config) + codec + RENDER_VERSION
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


@dataclass
class MediaCache:
    """Renders into ``run_dir`` once per key + record digest; scenes are loaded once per report.
    Attributes: run_dir, data (SDD root), codec (h264 or vp9), rendered (files rendered now)."""

    run_dir: Path
    data: str | Path | None = None
    codec: str = "h264"
    rendered: int = 0

    def __post_init__(self) -> None:
        self._scenes: dict[tuple[str, str], object] = {}  # (scene id, synthetic plaza)

    def _scene(self, rec: EpisodeRecord):
        sid = (rec.meta.get("scene_id", ""), json.dumps(rec.meta.get("scenario", {}).get("synthetic"), sort_keys=True))
        if sid not in self._scenes:
            self._scenes[sid] = scene_of_record(rec, self.data)
        return self._scenes[sid]

    def _path(self, rec: EpisodeRecord, folder: str, config: RenderConfig, suffix: str, codec: str = "") -> Path:
        stem = hashlib.sha256(rec.key.encode()).hexdigest()[:12]
        path = self.run_dir / folder / f"{stem}_{record_digest(rec, config, codec)}{suffix}"
        for old in path.parent.glob(f"{stem}_*{suffix}"):  # an older rendering of the same key: replaced
            if old != path:
                old.unlink(missing_ok=True)
        return path

    def video(self, rec: EpisodeRecord) -> Path:
        """The episode's browser-playable video (rendered now unless cached)."""
        suffix = video_suffix(self.codec)
        path = self._path(rec, VIDEOS_DIR, VIDEO_CONFIG, suffix, self.codec)
        if not path.is_file():
            frames = record_frames(rec, self._scene(rec), load_arrays(rec), VIDEO_CONFIG)
            write_video(frames, path, fps=1.0 / rec.dt_s, codec=self.codec)
            self.rendered += 1
        return path

    def thumbnail(self, rec: EpisodeRecord) -> Path:
        """A small JPEG of the episode at its closest approach to an agent (rendered now unless cached)."""
        path = self._path(rec, THUMBS_DIR, THUMB_CONFIG, ".jpg")
        if not path.is_file():
            d = np.asarray(rec.min_dist_agents_m, float)
            t = int(np.argmin(d[1:])) + 1 if len(d) > 1 and np.isfinite(d[1:]).any() else len(rec.robot) - 1
            frame = next(record_frames(rec, self._scene(rec), load_arrays(rec), THUMB_CONFIG, steps=[max(t, 1)]))
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".part.jpg")
            cv2.imwrite(str(tmp), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 70])
            tmp.replace(path)
            self.rendered += 1
        return path
