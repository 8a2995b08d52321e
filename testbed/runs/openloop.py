"""The TrajNet test figures (px) of a forecaster for the side-by-side table, cached by checkpoint id."""

from __future__ import annotations

import json
import os
from pathlib import Path

from forecaster.data.root import DataRootError


def cache_dir() -> Path:
    return Path(os.environ.get("LOOPCAST_CACHE", Path.home() / ".cache" / "loopcast")) / "trajnet_eval"


def trajnet_test_scores(name: str, data: str | Path | None = None) -> dict | None:
    """``{'min_ade_px', 'min_fde_px', 'k', 'hash', 'samples'}`` on the TrajNet test split, or None without SDD data.
    Cached per forecaster name and checkpoint id, so a report does not re-evaluate an unchanged model."""
    from forecaster.data.trajnet import load_split
    from forecaster.evaluate import evaluate
    from testbed import plugins

    try:
        digest = plugins.forecaster_checkpoint(name)
        path = cache_dir() / f"{name.replace(':', '_').replace('/', '_')}_{digest}.json"
        if path.is_file():
            return json.loads(path.read_text())
        samples = load_split("test", data)
        res = evaluate(plugins.forecaster(name), samples, data)[0]
    except (DataRootError, FileNotFoundError):
        return None
    out = {"min_ade_px": res.min_ade_px, "min_fde_px": res.min_fde_px, "k": res.k, "hash": digest, "samples": res.samples}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out))
    return out
