"""What a run folder is: scenario files, command line, date, loopcast version and commit, data root
digest, machine. ``testbed run`` writes ``provenance.json`` before the first episode; every summary
(md, html) starts with it, so a table found on its own still says where it came from.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

PROVENANCE_FILE = "provenance.json"


def git_commit() -> str | None:
    """The loopcast checkout's commit (``+dirty`` with uncommitted changes to tracked files); None outside git."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip()[:12] + ("+dirty" if dirty else "")


def data_digest(data: str | Path | None) -> str | None:
    """A digest of the data root's file list (relative paths and sizes, not contents: fast on a large root,
    and it changes when a file is added, removed or rewritten to another size); None without a root."""
    root = data or os.environ.get("LOOPCAST_SDD")
    if not root or not Path(root).is_dir():
        return None
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            p = Path(dirpath) / name
            try:
                h.update(f"{p.relative_to(root)}\0{p.stat().st_size}\n".encode())
            except OSError:
                continue
    return h.hexdigest()[:16]


def machine() -> str:
    """Host, OS, CPU count and Python version, in one line."""
    return (f"{platform.node()} · {platform.system()} {platform.release()} · {platform.machine()} · "
            f"{os.cpu_count()} CPUs · Python {platform.python_version()}")


def facts(data: str | Path | None = None, argv: list[str] | None = None) -> dict:
    """This process's provenance: command, date (UTC), version, commit, data root and digest, machine."""
    from forecaster import __version__

    argv = sys.argv if argv is None else argv
    prog = "testbed" if argv and argv[0].endswith(("cli.py", "testbed")) else Path(argv[0]).name if argv else "?"
    root = data or os.environ.get("LOOPCAST_SDD")
    return {"command": shlex.join([prog, *argv[1:]]), "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "loopcast_version": __version__, "commit": git_commit(), "data_root": str(root) if root else None,
            "data_digest": data_digest(root), "machine": machine()}


def record_run(run_dir: str | Path, scenario_files: list[str], data: str | Path | None = None) -> dict:
    """Write ``provenance.json`` for a run about to start. Its fields are this run's; the runs that wrote the
    folder before it (a staged run: one forecaster set after another, or a resumed one) are kept, oldest first,
    under ``earlier`` (command, date, commit), so a report names every command its records came from."""
    from testbed.scenario.loader import file_hash

    run_dir = Path(run_dir)
    path = run_dir / PROVENANCE_FILE
    earlier = run_stages(json.loads(path.read_text()) if path.is_file() else {})
    info = {**facts(data), "scenario_files": [[str(p), file_hash(p)] for p in scenario_files], "earlier": earlier}
    run_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(info, indent=2) + "\n")
    return info


def run_stages(provenance: dict) -> list[dict]:
    """Every run that wrote a folder, oldest first: {command, date, commit} of ``earlier`` and of the latest."""
    latest = [{k: provenance.get(k) for k in ("command", "date", "commit")}] if provenance else []
    return [*provenance.get("earlier", []), *latest]


def describe(run_dir: str | Path, summary: dict, data: str | Path | None = None) -> dict:
    """What a summary shows about itself: the run's provenance (``provenance.json``, or what the records say
    for a folder written before it existed) and the facts of the report being written now."""
    path = Path(run_dir) / PROVENANCE_FILE
    run = json.loads(path.read_text()) if path.is_file() else {}
    files = run.get("scenario_files") or summary.get("scenario_files") or []
    return {"run_command": run.get("command"), "run_date": run.get("date"), "run_commit": run.get("commit"),
            "run_stages": run_stages(run),
            "scenario_files": [f"{f[0]} (sha {str(f[1])[:12]})" if isinstance(f, (list, tuple)) else str(f) for f in files],
            "loopcast_version": run.get("loopcast_version") or summary.get("loopcast_version"),
            "data_root": run.get("data_root"), "data_digest": run.get("data_digest"), "machine": run.get("machine"),
            "report": facts(data)}


def header_md(run_dir: str | Path, summary: dict, data: str | Path | None = None) -> str:
    """The markdown header of summary.md: title and one line per provenance fact."""
    d = describe(run_dir, summary, data)
    rep = d["report"]
    unknown = "unknown (run folder written before provenance.json)"
    lines = [f"# loopcast run report: {Path(run_dir).name}", "",
             f"- scenario files: {', '.join(d['scenario_files']) or '–'}",
             f"- run command: `{d['run_command']}`" if d["run_command"] else f"- run command: {unknown}",
             *([f"- this folder was written by {len(d['run_stages'])} runs, oldest first:"]
               + [f"  - `{st['command']}` ({st['date']}, commit {st['commit'] or '–'})" for st in d["run_stages"]]
               if len(d["run_stages"]) > 1 else []),
             f"- run date: {d['run_date'] or unknown}; loopcast {d['loopcast_version']} commit {d['run_commit'] or '–'}",
             f"- data root: {d['data_root'] or '–'} (digest {d['data_digest'] or '–'})",
             f"- machine: {d['machine'] or unknown}",
             f"- this report: `{rep['command']}` on {rep['date']}, commit {rep['commit'] or '–'}", "", ""]
    return "\n".join(lines)
