"""Episode videos that browsers play: RGB frames to H.264 MP4 (or VP9 WebM) with PyAV.

PyAV (PyPI wheel ``av``) bundles its own FFmpeg with libx264 and libvpx, so no system ffmpeg is
needed. H.264 in an MP4 (yuv420p, ``+faststart``) plays in Chrome/Chromium, Firefox and Safari;
VP9 in WebM is the fallback for a browser built without H.264. OpenCV's ``mp4v`` (MPEG-4 part 2),
used before, plays in no browser.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

CODECS = {"h264": ("libx264", ".mp4"), "vp9": ("libvpx-vp9", ".webm")}


def video_suffix(codec: str) -> str:
    """The file suffix of a codec's container (``.mp4`` for h264, ``.webm`` for vp9)."""
    if codec not in CODECS:
        raise ValueError(f"unknown video codec {codec!r}; expected one of {sorted(CODECS)}")
    return CODECS[codec][1]


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 10.0, codec: str = "h264",
                crf: int = 30) -> Path:
    """Encode RGB uint8 frames [H, W, 3] (all the same size) to ``path``; returns it.

    Odd sizes are padded by one pixel (yuv420p needs even ones). ``crf``: quality (lower is
    better and larger; 30 keeps an 18 s 480 px episode near 100-300 kB). Raises ValueError for no
    frames, mismatched sizes or an unknown codec; the file is written to a temporary name first,
    so a failed encode never leaves a file that looks complete.
    """
    import av

    path = Path(path)
    name, _ = CODECS.get(codec, (None, None))
    if name is None:
        raise ValueError(f"{path}: unknown video codec {codec!r}; expected one of {sorted(CODECS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".part" + path.suffix)
    n, size = 0, None
    container = av.open(str(tmp), "w", options={"movflags": "+faststart"} if codec == "h264" else {})
    try:
        stream = None
        for frame in frames:
            frame = np.asarray(frame)
            if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
                raise ValueError(f"{path}: frame {n} has shape {frame.shape} dtype {frame.dtype}, expected uint8 [H, W, 3]")
            if stream is None:
                size = frame.shape[:2]
                stream = container.add_stream(name, rate=int(round(fps)))
                stream.width, stream.height = size[1] + size[1] % 2, size[0] + size[0] % 2
                stream.pix_fmt = "yuv420p"
                stream.options = ({"crf": str(crf), "preset": "veryfast"} if codec == "h264"
                                  else {"crf": str(crf + 4), "b": "0", "deadline": "realtime", "cpu-used": "8", "row-mt": "1"})
            elif frame.shape[:2] != size:
                raise ValueError(f"{path}: frame {n} is {frame.shape[1]}x{frame.shape[0]}, expected {size[1]}x{size[0]}")
            if size[0] % 2 or size[1] % 2:
                frame = np.pad(frame, ((0, size[0] % 2), (0, size[1] % 2), (0, 0)), mode="edge")
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
            n += 1
        if stream is not None:
            for packet in stream.encode():
                container.mux(packet)
    finally:
        container.close()
    if n == 0:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"{path}: no frames to write")
    tmp.replace(path)
    return path


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """H.264 MP4 (browser-playable): ``write_video`` with ``codec='h264'``."""
    return write_video(frames, path, fps, "h264")


def probe_video(path: str | Path) -> dict:
    """Codec name, decoded frame count, width and height of a video file (read back with PyAV)."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = sum(1 for _ in c.decode(s))
        return {"codec": s.codec_context.name, "frames": frames, "width": s.codec_context.width,
                "height": s.codec_context.height}
