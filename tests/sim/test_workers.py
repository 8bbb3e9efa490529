"""The pools' worker set-up (``sim.workers``)."""

import multiprocessing
import os
import signal
import time

from sim.workers import quiet_worker


def _quiet_then_wait(ready) -> None:
    quiet_worker()
    ready.set()
    time.sleep(60)


def test_a_worker_ends_at_once_by_the_signal_on_ctrl_c():
    ctx = multiprocessing.get_context("spawn")  # as the pools start their workers
    ready = ctx.Event()
    worker = ctx.Process(target=_quiet_then_wait, args=(ready,))
    worker.start()
    try:
        assert ready.wait(60)
        os.kill(worker.pid, signal.SIGINT)
        worker.join(30)
        # Python's own handler would raise KeyboardInterrupt in the sleep: a traceback, exit code 1
        assert worker.exitcode == -signal.SIGINT
    finally:
        if worker.is_alive():
            worker.kill()
            worker.join()
