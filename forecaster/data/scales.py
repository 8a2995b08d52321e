"""Pixel-to-metre scales per video (``scales/estimated_scales.yaml``, ``trajnet_scene_scales.csv``)."""

from __future__ import annotations

import csv
from functools import lru_cache
from pathlib import Path

import yaml

from forecaster.data.root import require_file


@lru_cache(maxsize=8)
def load_scales(root: Path) -> dict[str, float]:
    """``{'<scene>_<video>': meters_per_pixel}`` for every video in ``estimated_scales.yaml``."""
    path = require_file(root / "scales" / "estimated_scales.yaml", "pixel-to-metre scales")
    try:
        with open(path) as fh:
            raw = yaml.safe_load(fh)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not readable YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a mapping scene -> video -> {{scale: ...}}, got {type(raw).__name__}")
    scales: dict[str, float] = {}
    for scene, videos in raw.items():
        for video, entry in (videos.items() if isinstance(videos, dict) else [("?", None)]):
            if not isinstance(entry, dict) or "scale" not in entry:
                raise ValueError(f"{path}: entry {scene}/{video} has no 'scale' field")
            try:
                scales[f"{str(scene).strip()}_{str(video).strip().replace('video', '')}"] = float(entry["scale"])
            except (TypeError, ValueError):
                raise ValueError(f"{path}: entry {scene}/{video}: scale {entry['scale']!r} is not a number") from None
    return scales


@lru_cache(maxsize=8)
def load_trajnet_scene_table(root: Path) -> dict[str, dict[str, str]]:
    """Rows of ``trajnet_scene_scales.csv`` keyed by scene id (split, scale, n_traj)."""
    path = require_file(root / "scales" / "trajnet_scene_scales.csv", "TrajNet scene table")
    with open(path, newline="") as fh:
        rows = [{k.strip(): (v or "").strip() for k, v in row.items() if k} for row in csv.DictReader(fh)]
    if rows and "sceneId" not in rows[0]:
        raise ValueError(f"{path}: no sceneId column (columns: {', '.join(rows[0])})")
    return {row["sceneId"]: row for row in rows}


def meters_per_pixel(root: Path, scene_id: str) -> float:
    """Scale of one video; error lists the known ids when it is unknown."""
    scales = load_scales(root)
    if scene_id not in scales:
        raise KeyError(f"no scale for scene {scene_id!r} in {root}/scales/estimated_scales.yaml; known: {', '.join(sorted(scales))}")
    return scales[scene_id]
