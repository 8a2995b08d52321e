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
    with open(path) as fh:
        raw = yaml.safe_load(fh)
    scales: dict[str, float] = {}
    for scene, videos in raw.items():
        for video, entry in videos.items():
            if not isinstance(entry, dict) or "scale" not in entry:
                raise ValueError(f"{path}: entry {scene}/{video} has no 'scale' field")
            scales[f"{scene}_{video.replace('video', '')}"] = float(entry["scale"])
    return scales


@lru_cache(maxsize=8)
def load_trajnet_scene_table(root: Path) -> dict[str, dict[str, str]]:
    """Rows of ``trajnet_scene_scales.csv`` keyed by scene id (split, scale, n_traj)."""
    path = require_file(root / "scales" / "trajnet_scene_scales.csv", "TrajNet scene table")
    with open(path, newline="") as fh:
        return {row["sceneId"]: row for row in csv.DictReader(fh)}


def meters_per_pixel(root: Path, scene_id: str) -> float:
    """Scale of one video; error lists the known ids when it is unknown."""
    scales = load_scales(root)
    if scene_id not in scales:
        raise KeyError(f"no scale for scene {scene_id!r} in {root}/scales/estimated_scales.yaml; known: {', '.join(sorted(scales))}")
    return scales[scene_id]
