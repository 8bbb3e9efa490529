"""The pools' worker set-up (``sim.workers``)."""

import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from sim.workers import held_interrupts, quiet_worker


def _quiet_then_wait(ready) -> None:
    quiet_worker()
    ready.set()
    time.sleep(60)


def test_a_worker_ends_at_once_by_the_signal_on_ctrl_c(interruptible):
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


def _start_slowly_then_quiet(started, ready) -> None:
    started.set()
    time.sleep(1)  # as a worker still importing its modules and unpickling its set-up
    _quiet_then_wait(ready)


def test_a_worker_still_starting_ends_quietly_on_ctrl_c(interruptible, capfd):
    ctx = multiprocessing.get_context("spawn")
    started, ready = ctx.Event(), ctx.Event()
    worker = ctx.Process(target=_start_slowly_then_quiet, args=(started, ready))
    with held_interrupts():
        worker.start()
    try:
        assert started.wait(60)
        os.kill(worker.pid, signal.SIGINT)  # before its quiet_worker
        worker.join(30)
        assert worker.exitcode == -signal.SIGINT and not ready.is_set()
        # not held, Python's own handler raises KeyboardInterrupt in the sleep: a traceback
        assert "Traceback" not in capfd.readouterr().err
    finally:
        if worker.is_alive():
            worker.kill()
            worker.join()


def test_a_ctrl_c_held_in_this_thread_is_raised_as_the_block_ends(interruptible):
    reached = False
    with pytest.raises(KeyboardInterrupt), held_interrupts():
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        time.sleep(0.05)  # held: nothing raised here
        reached = True
    assert reached


def test_interrupts_stay_held_while_a_pool_starts_its_helper_process():
    # the first spawned pool of a process starts multiprocessing's resource tracker, and starting
    # it unblocks SIGINT in the calling thread: the workers after it would start unprotected
    code = ("import multiprocessing, signal\n"
            "from sim.workers import held_interrupts\n"
            "with held_interrupts():\n"
            "    multiprocessing.get_context('spawn').Lock()  # registers with the tracker, starting it\n"
            "    print(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))\n")
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def test_a_worker_keeps_a_sigint_it_inherited_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a script's background job starts
    try:
        quiet_worker()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
