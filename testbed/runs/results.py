"""The run folder's ``episodes.jsonl``: appended atomically per episode, read back with resume semantics."""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import replace
from pathlib import Path

from testbed.runs.record import EpisodeRecord, write_arrays

EPISODES_FILE = "episodes.jsonl"


def append_record(run_dir: Path, rec: EpisodeRecord) -> EpisodeRecord:
    """One JSON line per finished episode, flushed and fsync'd, so a crash loses nothing already written.
    The arrays sidecar is written (atomically) first, so a line never points at a missing file."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rec = write_arrays(run_dir, rec)
    line = json.dumps(rec.to_json(), separators=(",", ":")) + "\n"
    path = run_dir / EPISODES_FILE
    with open(path, "a+b") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() > 0:  # a killed writer may have left a partial last line: start on a fresh one
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                fh.write(b"\n")
        fh.write(line.encode())
        fh.flush()
        os.fsync(fh.fileno())
    return rec


def read_records(run_dir: Path) -> list[EpisodeRecord]:
    """All complete records; a corrupt line is skipped with a warning naming file and line, never counted.
    When a key appears twice (an episode rerun after a failure), the last record wins."""
    path = Path(run_dir) / EPISODES_FILE
    if not path.is_file():
        return []
    by_key: dict[str, EpisodeRecord] = {}
    with open(path) as fh:
        for i, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = replace(EpisodeRecord.from_json(json.loads(line)), run_dir=str(run_dir))
            except (json.JSONDecodeError, TypeError, KeyError) as exc:
                warnings.warn(f"{path}:{i}: skipping corrupt episode line ({type(exc).__name__}: {exc})", stacklevel=2)
                continue
            by_key[rec.key] = rec
    return list(by_key.values())


def finished_keys(run_dir: Path, retry_failed: bool = False) -> dict[str, str | None]:
    """Keys already done (ok, and failed unless ``retry_failed``) -> the digest of the scenario they ran.
    A rerun skips a key only when its scenario is unchanged (same start, goal, window, seed, options)."""
    return {r.key: r.meta.get("scenario_digest") for r in read_records(run_dir) if r.ok or not retry_failed}
