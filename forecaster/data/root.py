"""Where the SDD data lives: ``--data DIR`` or the ``LOOPCAST_SDD`` environment variable."""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "LOOPCAST_SDD"
EXPECTED_LAYOUT = (
    "trajnet/{train,test}_trajnet.csv, scenes/<scene>_<video>/reference.jpg, "
    "annotations/<scene>_<video>/annotations.txt, scales/estimated_scales.yaml"
)


class DataRootError(FileNotFoundError):
    """The SDD root is missing or lacks a file; the message says where and what."""


def cache_root() -> Path:
    """Where derived files are cached (``$LOOPCAST_CACHE``, default ``~/.cache/loopcast``); never the repo."""
    return Path(os.environ.get("LOOPCAST_CACHE", Path.home() / ".cache" / "loopcast"))


def resolve_data_root(data: str | os.PathLike | None = None) -> Path:
    """Return the SDD root from the argument, else ``$LOOPCAST_SDD``; one clear error if neither works."""
    if data is not None:
        root, origin = Path(data), "--data"
    elif os.environ.get(ENV_VAR):
        root, origin = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        raise DataRootError(
            f"no SDD data root: pass --data DIR or set {ENV_VAR} (e.g. export {ENV_VAR}=../shared/sdd); "
            f"it should contain {EXPECTED_LAYOUT}"
        )
    if not root.is_dir():
        raise DataRootError(f"SDD data root {root} (from {origin}) is not a directory; it should contain {EXPECTED_LAYOUT}")
    return root.resolve()


def require_file(path: Path, what: str) -> Path:
    """Return ``path`` or raise naming the file and what it is for."""
    if not path.is_file():
        raise DataRootError(f"missing {what}: {path} does not exist (SDD root layout: {EXPECTED_LAYOUT})")
    return path


def data_available(data: str | os.PathLike | None = None) -> bool:
    try:
        resolve_data_root(data)
        return True
    except DataRootError:
        return False
