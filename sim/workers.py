"""Starting the worker processes of the project's pools (a dataset build's, the 2D judge's, the
robot check's) so that a Ctrl-C ends them quietly.

The pools spawn their workers, so none inherits the parent's OpenGL context or threads. A Ctrl-C
at the terminal reaches every process of the group: the parent says "interrupted" and ends its
pool, and a worker ends at once, by the signal's default action, without a KeyboardInterrupt
traceback of its own. Workers are started inside ``held_interrupts`` and run ``quiet_worker``
first (``initializer=quiet_worker``), so this holds also for a worker still importing its
modules when the Ctrl-C comes. A half-written file of a worker is never taken for a whole one:
every write is atomic.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing import resource_tracker


@contextmanager
def held_interrupts() -> Iterator[None]:
    """SIGINT blocked in this thread while the block runs, for the processes it starts: a spawned
    process keeps the signal mask, so a Ctrl-C that reaches a worker before its ``quiet_worker``
    waits for it, then ends the worker by the default action. This process still gets a Ctrl-C
    that comes meanwhile: at once through another of its threads, if it has one, else as the
    block ends; keep the block short."""
    if not hasattr(signal, "pthread_sigmask"):  # no signal masks on this platform
        yield
        return
    # the spawned pools' helper process; starting, it unblocks SIGINT here, so it starts first
    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def quiet_worker() -> None:
    """A worker's first step: SIGINT takes its default action, then is unblocked (a pending one ends
    the worker here). A SIGINT the worker inherited ignored, as a job a script started in the
    background has it, stays ignored."""
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
