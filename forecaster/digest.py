"""Short content digests that identify what a forecaster's output depends on (records, result caches)."""

from __future__ import annotations

import hashlib
import inspect
from pathlib import Path


def source_digest(cls: type, *files: str | Path, extra: str = "") -> str:
    """16-hex digest of a class's source file, extra files (weights, fitted parameters) and a parameter string."""
    h = hashlib.sha256()
    src = inspect.getsourcefile(cls)
    if src:
        h.update(Path(src).read_bytes())
    for f in files:
        if f and Path(f).is_file():
            h.update(Path(f).read_bytes())
    h.update(extra.encode())
    return h.hexdigest()[:16]
