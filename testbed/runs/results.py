"""The run folder's ``episodes.jsonl``: appended atomically per episode, read back with resume semantics."""

from __future__ import annotations

import json
import os
import warnings
from contextlib import contextmanager
from dataclasses import replace
from typing import Iterator
from pathlib import Path

from testbed.runs.record import EpisodeRecord, write_arrays

EPISODES_FILE = "episodes.jsonl"
LOCK_FILE = ".lock"


class RunFolderBusy(ValueError):
    """Another live run is writing to this run folder."""


@contextmanager
def run_lock(run_dir: Path, force: bool = False) -> Iterator[Path]:
    """Keep two runs out of one folder: ``<run_dir>/.lock`` holds the running process's pid. A lock
    left by a process that no longer exists (killed with SIGKILL) is taken over, with a warning;
    ``force`` takes over a live one too (both runs then append; resume keys keep records consistent)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_FILE
    while True:
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            break
        except FileExistsError:
            try:
                pid = int(path.read_text().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            alive = pid > 0 and _alive(pid)
            if alive and not force:
                raise RunFolderBusy(f"{run_dir} is in use by another run (pid {pid}, see {path}); wait for it, "
                                    f"give another --out, or --force") from None
            warnings.warn(f"{path}: taking over the lock of " + (f"the live run pid {pid} (--force): both now run the same "
                          f"episodes" if alive else f"a run that is no longer running (pid {pid})"), stacklevel=3)
            path.unlink(missing_ok=True)
    with os.fdopen(fd, "w") as fh:
        fh.write(str(os.getpid()))
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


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
            except (ValueError, TypeError, KeyError) as exc:  # JSONDecodeError is a ValueError
                warnings.warn(f"{path}:{i}: skipping corrupt episode line ({type(exc).__name__}: {exc})", stacklevel=2)
                continue
            by_key[rec.key] = rec
    return list(by_key.values())


def finished_keys(run_dir: Path, retry_failed: bool = False) -> dict[str, EpisodeRecord]:
    """Keys already done (ok, and failed unless ``retry_failed``) -> their record; the sweep reruns a key
    whose record ran another scenario, settings, checkpoint or data root (testbed/runs/sweep.py)."""
    return {r.key: r for r in read_records(run_dir) if r.ok or not retry_failed}
