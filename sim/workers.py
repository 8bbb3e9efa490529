"""What every worker process of the project's pools runs first (``initializer=quiet_worker``).

The pools (a dataset build's, the 2D judge's, the robot check's) spawn their workers, so none
inherits the parent's OpenGL context or threads. A Ctrl-C at the terminal reaches every process
of the group: the parent says "interrupted" and ends its pool, and a worker ends at once, by the
signal's default action, without a KeyboardInterrupt traceback of its own. A half-written file of
a worker is never taken for a whole one: every write is atomic.
"""

from __future__ import annotations

import signal


def quiet_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
