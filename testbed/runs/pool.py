"""Episodes on N worker processes, one episode per worker at a time, that survive each other's crashes.

Why not ``concurrent.futures.ProcessPoolExecutor``: when one of its workers dies, every pending
future fails with ``BrokenProcessPool`` and the executor cannot say which episode the dead worker
was running. Here each worker has its own pipe, so a death (SIGKILL, out of memory, a segfault in
a native library) fails exactly the episode it was running, with the signal in the reason; a new
worker takes its place and the rest go on. Workers ignore Ctrl-C; the parent decides when to stop.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any, Callable, Sequence

from testbed.runs.stopping import StopRequest

JOIN_TIMEOUT_S = 10.0


def _worker_main(conn: Connection, fn: Callable, setup: Callable[[], None] | None) -> None:
    from testbed.runs.stopping import ignore_signals_in_worker

    ignore_signals_in_worker()
    if setup is not None:
        setup()
    while True:
        try:
            job = conn.recv()
        except EOFError:  # the parent is gone
            return
        if job is None:
            return
        try:
            out = ("ok", fn(*job))
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which records the episode as failed
            out = ("error", f"{type(exc).__name__}: {exc}")
        conn.send(out)


@dataclass
class _Worker:
    process: Any
    conn: Connection
    job: Any = None  # the task it is running, None when idle


def death_reason(exitcode: int | None) -> str:
    """``killed by SIGKILL`` for a negative exit code, else ``exit code N``."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def run_in_processes(tasks: Sequence, fn: Callable, args: Callable[[Any], tuple], workers: int,
                     on_result: Callable[[Any, Any], None], on_failure: Callable[[Any, str], None],
                     stop: StopRequest, setup: Callable[[], None] | None = None) -> int:
    """Run ``fn(*args(task))`` for every task on ``workers`` spawned processes; returns how many finished.

    ``on_result(task, value)`` and ``on_failure(task, reason)`` are called in this process as each one
    ends. After ``stop.requested`` no task is started; the running ones finish. On ``HardStop`` (or
    any error here) every worker is killed and what was running is dropped.
    """
    ctx = mp.get_context("spawn")
    queue, finished = deque(tasks), 0
    pool: list[_Worker] = []

    def start() -> _Worker:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, fn, setup), daemon=True)
        proc.start()
        child.close()
        return _Worker(proc, parent)

    def dispatch() -> None:
        while queue and not stop.requested:
            idle = next((w for w in pool if w.job is None), None)
            if idle is None and len(pool) < workers:
                idle = start()
                pool.append(idle)
            if idle is None:
                return
            idle.job = queue.popleft()
            idle.conn.send(args(idle.job))

    try:
        while True:
            dispatch()
            busy = [w for w in pool if w.job is not None]
            if not busy:
                return finished
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            ended = []
            for w in busy:
                if w.conn not in ready and w.process.sentinel not in ready:
                    continue
                task, w.job = w.job, None
                out = _receive(w)
                if out is None:  # died while running: fail this task, replace the worker
                    w.process.join(JOIN_TIMEOUT_S)
                    out = ("died", f"worker died: {death_reason(w.process.exitcode)}")
                    pool.remove(w)
                    w.conn.close()
                ended.append((task, out))
            dispatch()  # idle workers start their next episode before this process saves the last ones
            for task, (status, value) in ended:
                (on_result if status == "ok" else on_failure)(task, value)
                finished += 1
    finally:
        _shut_down(pool)


def _receive(w: _Worker):
    if not w.conn.poll():
        return None
    try:
        return w.conn.recv()
    except (EOFError, OSError):
        return None


def _shut_down(pool: list[_Worker]) -> None:
    """Idle workers get a polite stop; a worker still running a task (hard stop, error) is killed."""
    for w in pool:
        try:
            if w.job is None:
                w.conn.send(None)
            else:
                w.process.kill()
        except (BrokenPipeError, OSError):
            pass
    for w in pool:
        w.process.join(JOIN_TIMEOUT_S)
        if w.process.is_alive():
            w.process.kill()
            w.process.join(JOIN_TIMEOUT_S)
        w.conn.close()
