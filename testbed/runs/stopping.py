"""Ctrl-C and SIGTERM during a run: the first signal stops starting episodes (the running ones finish
and are saved), the second stops at once (the running ones are abandoned, never recorded).

The handler only sets a flag on the first signal, so an episode running in this process is not
disturbed (a KeyboardInterrupt inside the MPC solver would turn into a fallback command and an
episode recorded ``ok`` that differs from an uninterrupted run).
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_INTERRUPTED = 130  # the shell's code for "ended by SIGINT"


class HardStop(BaseException):
    """The second signal: leave now. A BaseException, so ``except Exception`` in episode code lets it pass."""


class RunInterrupted(Exception):
    """The run stopped early on a signal; what finished is saved. Attributes: ran, left, run_dir, hard
    (a second signal: the episodes that were running were abandoned, not recorded)."""

    def __init__(self, ran: int, left: int, run_dir: str, hard: bool = False) -> None:
        how = "stopped at once" if hard else "interrupted"
        super().__init__(f"{how}: {ran} episode(s) finished and saved in {run_dir}, {left} not run")
        self.ran, self.left, self.run_dir, self.hard = ran, left, run_dir, hard


@dataclass
class StopRequest:
    """Set by the signal handler. ``requested``: start nothing new; ``hard``: abandon what is running."""

    requested: bool = False
    hard: bool = False
    signal_name: str = ""


@contextmanager
def stop_on_signals(announce: bool = True) -> Iterator[StopRequest]:
    """Install the two-stage handler for SIGINT and SIGTERM for the duration of a run (main thread only;
    elsewhere, e.g. inside a test runner's thread, the request just never fires)."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handle(signum, _frame) -> None:
        name = signal.Signals(signum).name
        if stop.requested:
            stop.hard = True
            raise HardStop(name)
        stop.requested, stop.signal_name = True, name
        if announce:
            print(f"\n{name}: finishing the running episode(s), starting no new ones "
                  f"(again to stop at once, abandoning them)", file=sys.stderr, flush=True)

    previous = {s: signal.signal(s, handle) for s in SIGNALS}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def ignore_signals_in_worker() -> None:
    """Workers ignore Ctrl-C (the terminal sends it to the whole process group): the parent owns the shutdown."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
