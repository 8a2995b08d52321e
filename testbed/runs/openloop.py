"""The TrajNet test figures (px) of each forecaster for the side-by-side table.

A figure depends on the forecaster (its checkpoint id), the data root (``provenance.data_digest``: its file list
and sizes) and the test split's bytes (``trajnet/test_trajnet.{npz,csv}``, which a same-size edit changes), so
all three name the cache file (``$LOOPCAST_CACHE/trajnet_eval``, default ``~/.cache/loopcast``): a changed model
or data root is evaluated again, never shown from an old cache. A forecaster whose evaluation fails (it raises,
returns NaN or wrong shapes, or no longer matches the checkpoint the run's episodes used) gets no figures and a
reason; every other forecaster is unaffected. ``TrajnetTable.line`` says where the figures came from.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from forecaster.data.root import DataRootError, resolve_data_root


def cache_dir() -> Path:
    from forecaster.data.root import cache_root

    return cache_root() / "trajnet_eval"


@dataclass(frozen=True)
class TrajnetTable:
    """TrajNet test figures of a set of forecasters.

    Attributes:
        scores: {forecaster: {'min_ade_px', 'min_fde_px', 'k', 'hash' (checkpoint id), 'samples', 'data_digest',
            'split_digest', 'cache_file'}} for those evaluated now or read from the cache.
        errors: {forecaster: reason} for those whose evaluation failed.
        origin: {forecaster: 'cache PATH' | 'evaluated now (cached to PATH)' | 'failed'}.
        line: one line for the report saying where the figures came from (or why there are none).
    """

    scores: dict[str, dict] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    origin: dict[str, str] = field(default_factory=dict)
    line: str = ""


SKIPPED = TrajnetTable(line="TrajNet test figures: not computed (--no-trajnet).")


TABLE_SPLITS = ("test", "val")


def trajnet_test_table(names: list[str], data: str | Path | None = None,
                       checkpoints: dict[str, str | None] | None = None, split: str = "test") -> TrajnetTable:
    """Figures of every forecaster in ``names`` (cached, see the module docstring). ``checkpoints``: the checkpoint
    id each forecaster's episodes recorded; a forecaster that loads with another one gets a reason, not figures.
    ``split``: ``test`` (the paper's protocol, the default) or ``val`` (the validation videos carved from train:
    what to look at while still choosing, so that iterating with ``testbed run`` never shows test figures)."""
    from forecaster.data.trajnet import load_split
    from testbed.runs.provenance import data_digest

    if split not in TABLE_SPLITS:
        raise ValueError(f"TrajNet split for the report must be one of {TABLE_SPLITS}, got {split!r}")
    file_split = "test" if split == "test" else "train"
    try:
        root = resolve_data_root(data)
        split_digest = _split_digest(root, file_split)
    except (DataRootError, FileNotFoundError) as exc:
        return TrajnetTable(line=f"TrajNet {split} figures: none (no SDD data root or TrajNet {file_split} split: {exc}).")
    digest = data_digest(root)
    # the test key is the one used before the split option existed, so its cached figures stay valid
    data_key = hashlib.sha256((f"{digest}/{split_digest}" + ("" if split == "test" else f"/{split}")).encode()).hexdigest()[:16]
    scores: dict[str, dict] = {}
    errors: dict[str, str] = {}
    origin: dict[str, str] = {}
    samples = None
    for name in names:
        try:
            cid = _checkpoint(name, (checkpoints or {}).get(name))
            path = cache_dir() / f"{_safe(name)}_{cid}_{data_key}.json"
            cached = _read_cache(path)
            if cached is not None:
                scores[name], origin[name] = cached, f"cache {path}"
                continue
            if samples is None:
                samples = load_split(split, root)
            scores[name] = _evaluate(name, samples, root, cid, digest, split_digest, path)
            origin[name] = f"evaluated now (cached to {path})"
        except Exception as exc:  # noqa: BLE001 - one forecaster's failure leaves every other row intact
            errors[name], origin[name] = f"{type(exc).__name__}: {exc}", "failed"
    return TrajnetTable(scores, errors, origin, _line(origin, root, digest, split))


def _checkpoint(name: str, recorded: str | None) -> str:
    from testbed import plugins

    cid = plugins.forecaster_checkpoint(name)
    if recorded and recorded != cid:
        raise ValueError(f"forecaster {name!r} now loads checkpoint {cid}, but the run's episodes used {recorded}: "
                         "TrajNet figures of another model are not shown beside them")
    return cid


def _evaluate(name: str, samples, root: Path, cid: str, digest: str | None, split: str, path: Path) -> dict:
    from forecaster.evaluate import evaluate
    from testbed import plugins

    res = evaluate(plugins.forecaster(name), samples, root)[0]
    out = {"min_ade_px": res.min_ade_px, "min_fde_px": res.min_fde_px, "k": res.k, "hash": cid, "samples": res.samples,
           "data_root": str(root), "data_digest": digest, "split_digest": split}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".part")
        tmp.write_text(json.dumps(out))
        tmp.replace(path)
    except OSError:
        pass  # an unwritable cache only costs the next report a re-evaluation
    return {**out, "cache_file": str(path)}


def _read_cache(path: Path) -> dict | None:
    """The cached figures, or None when absent or unreadable (then they are evaluated again)."""
    try:
        out = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return {**out, "cache_file": str(path)} if isinstance(out, dict) and "min_ade_px" in out else None


def _split_digest(root: Path, file_split: str = "test") -> str:
    """16-hex digest of the bytes of a TrajNet split's files present (the NPZ, the CSV)."""
    files = [root / "trajnet" / f"{file_split}_trajnet.{ext}" for ext in ("npz", "csv")]
    present = [f for f in files if f.is_file()]
    if not present:
        raise FileNotFoundError(f"no {files[0]} or {files[1]}")
    h = hashlib.sha256()
    for f in present:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def _safe(name: str) -> str:
    return name.replace(":", "_").replace("/", "_")


def _line(origin: dict[str, str], root: Path, digest: str | None, split: str = "test") -> str:
    """One line: the data root, then the cache file of each cached forecaster, those evaluated now, those failed."""
    cached = [how.removeprefix("cache ") for how in origin.values() if how.startswith("cache ")]
    now = [name for name, how in origin.items() if how.startswith("evaluated")]
    failed = [name for name, how in origin.items() if how == "failed"]
    parts = ([f"from cache {', '.join(cached)}"] if cached else []) + \
        ([f"evaluated now (cached in {cache_dir()}): {', '.join(now)}"] if now else []) + \
        ([f"failed (reason in its row): {', '.join(failed)}"] if failed else [])
    return f"TrajNet {split} figures (data root {root}, digest {digest}): {'; '.join(parts) or 'no forecasters'}."
