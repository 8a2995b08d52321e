"""Episode videos: RGB frames to MP4 with OpenCV's ``mp4v`` codec (no ffmpeg needed)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB uint8 frames [H, W, 3] (all the same size) to ``path``; returns it.

    Raises ValueError for no frames or mismatched sizes, RuntimeError when OpenCV cannot open
    a writer (a build without video support).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    size = None
    n = 0
    try:
        for frame in frames:
            frame = np.asarray(frame)
            if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
                raise ValueError(f"{path}: frame {n} has shape {frame.shape} dtype {frame.dtype}, expected uint8 [H, W, 3]")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
                if not writer.isOpened():
                    raise RuntimeError(f"{path}: OpenCV cannot open an mp4v video writer")
            elif (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"{path}: frame {n} is {frame.shape[1]}x{frame.shape[0]}, expected {size[0]}x{size[1]}")
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            n += 1
    finally:
        if writer is not None:
            writer.release()
    if n == 0:
        raise ValueError(f"{path}: no frames to write")
    return path
