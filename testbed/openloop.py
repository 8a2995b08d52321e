"""The TrajNet test figures (px) of a forecaster for the side-by-side table, cached by checkpoint hash."""

from __future__ import annotations

import hashlib
import inspect
import json
import os
from pathlib import Path

from forecaster.data.root import DataRootError


def cache_dir() -> Path:
    return Path(os.environ.get("LOOPCAST_CACHE", Path.home() / ".cache" / "loopcast")) / "trajnet_eval"


def forecaster_hash(forecaster) -> str:
    """Hash of what determines a forecaster's output: its class source and any checkpoint/parameter files."""
    h = hashlib.sha256()
    src = inspect.getsourcefile(type(forecaster))
    if src:
        h.update(Path(src).read_bytes())
    for attr in ("checkpoint_path", "params_path"):
        p = getattr(forecaster, attr, None)
        if p and Path(p).is_file():
            h.update(Path(p).read_bytes())
    params = getattr(forecaster, "params", None)
    if params is not None:
        h.update(repr(params).encode())
    return h.hexdigest()[:16]


def trajnet_test_scores(name: str, data: str | Path | None = None) -> dict | None:
    """``{'min_ade_px', 'min_fde_px', 'k', 'hash'}`` on the TrajNet test split, or None without SDD data."""
    from forecaster.data.trajnet import load_split
    from forecaster.evaluate import evaluate
    from testbed.sweep import cached_forecaster

    try:
        f = cached_forecaster(name)
        digest = forecaster_hash(f)
        path = cache_dir() / f"{name.replace(':', '_').replace('/', '_')}_{digest}.json"
        if path.is_file():
            return json.loads(path.read_text())
        samples = load_split("test", data)
        res = evaluate(f, samples, data)[0]
    except (DataRootError, FileNotFoundError):
        return None
    out = {"min_ade_px": res.min_ade_px, "min_fde_px": res.min_fde_px, "k": res.k, "hash": digest, "samples": res.samples}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out))
    return out
