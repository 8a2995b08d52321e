"""Windows of every agent class for the class-aware generator (issue 14), cut from the raw annotations.

TrajNet holds pedestrians only. The other SDD classes (bikers, skaters, carts, cars, buses) come
from the raw 30 fps annotations of the videos that have them, cut into TrajNet-format windows by
:mod:`forecaster.data.class_windows`: training windows only from **train** videos (TrajNet train
minus the validation videos), validation windows only from the **validation** videos; test videos
are never read here. Pedestrians keep coming from TrajNet, so the pedestrian distribution the
model is trained and selected on is unchanged.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from forecaster.data.annotations import annotated_scenes
from forecaster.data.class_windows import class_windows
from forecaster.data.scales import load_scales
from forecaster.data.trajnet import VAL_VIDEOS, WINDOW, TrajnetSamples
from forecaster.models.p2t.dataset import GridData, cache_dir, samples_grid_data
from forecaster.models.p2t.generator import class_index
from forecaster.models.p2t.grid import GridSpec

CLASS_SPLITS = ("train", "val")


def class_videos(split: str, data: str | Path | None = None) -> list[str]:
    """The annotated videos of ``split``: ``train`` = TrajNet train videos minus the validation videos,
    ``val`` = the validation videos (``forecaster.data.trajnet.VAL_VIDEOS``) that have annotations."""
    if split not in CLASS_SPLITS:
        raise ValueError(f"class windows: split must be one of {CLASS_SPLITS}, got {split!r}")
    from forecaster.data import load_split

    train_videos = set(load_split("train-full", data).scenes)
    annotated = [v for v in annotated_scenes(data) if v in train_videos]
    return [v for v in annotated if (v in VAL_VIDEOS) == (split == "val")]


def class_samples(videos: list[str], data: str | Path | None = None, stride: int = 4,
                  exclude: tuple[str, ...] = ("Pedestrian",)) -> TrajnetSamples:
    """Windows of every class but ``exclude`` from ``videos`` (``stride`` steps between starts), with
    their class in ``agent_class``; meta ids are 0..N-1 in video, class, track order."""
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    scales = load_scales(root)
    rows = [(v, lab, tid, fr, xy) for v in videos for lab, ws in class_windows(v, root, stride).items()
            if lab not in exclude for tid, fr, xy in ws]
    n = len(rows)
    return TrajnetSamples(
        meta_id=np.arange(n, dtype=np.int64), scene_id=np.array([r[0] for r in rows], dtype=str),
        track_id=np.array([r[2] for r in rows], dtype=np.int64),
        frames=np.array([r[3] for r in rows], dtype=np.int64).reshape(n, WINDOW),
        xy_px=np.array([r[4] for r in rows], dtype=np.float64).reshape(n, WINDOW, 2),
        meters_per_pixel=np.array([scales[r[0]] for r in rows], dtype=np.float64),
        source=f"class windows of {','.join(videos)} (stride {stride})", agent_class=np.array([r[1] for r in rows], dtype=str))


def load_class_grid_data(split: str, grid: GridSpec, data: str | Path | None = None,
                         stride: int = 4) -> tuple[GridData, np.ndarray, str]:
    """(GridData, class indices int64 [N], cache tag) of the non-pedestrian windows of ``split``'s
    annotated videos, cached on disk like the TrajNet splits; the tag names the videos, stride and grid."""
    from forecaster.data.root import resolve_data_root

    root = resolve_data_root(data)
    videos = class_videos(split, root)
    tag = hashlib.sha1(f"classes|{root}|{split}|{','.join(videos)}|{stride}|{grid.tag()}".encode()).hexdigest()[:10]
    path = cache_dir() / f"classes_{split}_{grid.tag()}_{tag}.npz"
    cls_path = path.with_name(path.stem + "_cls.npy")
    if path.is_file() and cls_path.is_file():
        return GridData.load(path), np.load(cls_path), tag
    s = class_samples(videos, root, stride)
    if not len(s):
        raise ValueError(f"class windows: no non-pedestrian windows in the {split} videos {videos} of {root}")
    gd, cls = samples_grid_data(s, grid, root), class_index(s.agent_class)
    gd.save(path)
    np.save(cls_path, cls)
    return gd, cls, tag


__all__ = ["CLASS_SPLITS", "class_samples", "class_videos", "load_class_grid_data"]
