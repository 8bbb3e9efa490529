"""Validate many (task, mesh, pose) items in worker processes; a bad item never stops the batch.

Each item runs ``validate.run_tool`` in a worker; a ``ValidateError`` (bad mesh, scene that does not
compile) or any other exception becomes an ``error`` verdict for that item, and so does a failure of
the executor itself. A worker that dies outright (a crash in native code) breaks the pool: the
items it may have held are rerun in a fresh one, and the first alone where none finishes before the
next crash, so the one that kills a worker is the only one marked. Any ``concurrent.futures``
executor can be passed in (a distributed one included); items and configs are plain, picklable
records.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from shapely.geometry import Polygon

from sim.specs import Pose, TaskSpec
from sim.workers import held_interrupts, quiet_worker
from validate.api import ValidateConfig, run_tool
from validate.errors import ConfigError, ValidateError
from validate.verdict import ERROR, SimVerdict


@dataclass(frozen=True)
class BatchItem:
    """One tool to validate.

    Attributes:
      key: a unique name (used for the video file name and in reports).
      task: the task.
      mesh: a mesh file path or (vertices, faces) arrays (tool frame, metres).
      pose: the pose to try (the 2D check's proving pose), or None to search.
      footprint: the tool's exact top-down polygon (tool frame) for the pose search, or None to
        take it from the convex hulls.
    """

    key: str
    task: TaskSpec
    mesh: Any
    pose: Pose | None = None
    footprint: Polygon | None = None


@dataclass(frozen=True)
class BatchResult:
    """The verdict of one item."""

    key: str
    verdict: SimVerdict


def validate_item(item: BatchItem, cfg: ValidateConfig, video_dir: str | None = None) -> BatchResult:
    """Runs one item; every exception becomes an ``error`` verdict naming it."""
    video = None if video_dir is None else os.path.join(video_dir, f"{_safe(item.key)}.mp4")
    try:
        verdict = run_tool(item.task, item.mesh, item.pose, cfg, video=video, footprint=item.footprint)
    except Exception as exc:  # noqa: BLE001 - a batch must finish
        verdict = error_verdict(exc, item.pose)
    return BatchResult(item.key, verdict)


def error_verdict(exc: Exception, pose: Pose | None) -> SimVerdict:
    """The ``error`` verdict of a tool whose check raised: a ``ValidateError`` (bad input) by its
    message, anything else as internal, with where it happened."""
    if isinstance(exc, ValidateError):
        return SimVerdict(False, ERROR, f"{type(exc).__name__}: {exc}", pose)
    where = traceback.extract_tb(exc.__traceback__)[-1]
    return SimVerdict(False, ERROR, f"internal {type(exc).__name__}: {exc} ({where.filename}:{where.lineno})", pose)


def run_batch(items: Iterable[BatchItem], workers: int = 1, cfg: ValidateConfig | None = None,
              video_dir: str | None = None, progress: Callable[[BatchResult], None] | None = None,
              executor: Executor | None = None) -> list[BatchResult]:
    """Validates every item; returns the results in the order of ``items``.

    Args:
      items: the items (keys must be unique).
      workers: worker processes; 1 runs in this process (no crash isolation).
      cfg: the validation config shared by all items.
      video_dir: write one MP4 per item there.
      progress: called once with each result as it is collected (e.g. to advance a progress bar).
      executor: use this executor instead of a process pool of ``workers``.
    """
    cfg = cfg or ValidateConfig()
    items = list(items)
    keys = [it.key for it in items]
    if len(set(keys)) != len(keys):
        twice = sorted(k for k, n in Counter(keys).items() if n > 1)
        raise ConfigError(f"BatchItem keys must be unique; given more than once: {twice[:5]}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    results: dict[str, BatchResult] = {}

    def done(result: BatchResult) -> None:
        results[result.key] = result
        if progress is not None:
            progress(result)

    if executor is None and workers == 1:
        for it in items:
            done(validate_item(it, cfg, video_dir))
    else:
        _run_pool(items, workers, cfg, video_dir, done, executor)
    return [results[k] for k in keys]


def _run_pool(items: list[BatchItem], workers: int, cfg: ValidateConfig, video_dir: str | None,
              done: Callable[[BatchResult], None], executor: Executor | None) -> None:
    """Runs the items in ``executor`` (or a pool of ``workers``), then reruns those a dying worker took
    with it in fresh pools of ``workers``; when no item of a rerun finishes before the next crash,
    the first is run alone, so every round settles at least one item and only a culprit is marked."""
    suspects = _run_round(executor if executor is not None else _new_pool(workers), items, cfg, video_dir, done,
                          shutdown=executor is None)
    while suspects:
        broken = _run_round(_new_pool(workers), suspects, cfg, video_dir, done, shutdown=True)
        if len(broken) == len(suspects):
            first, *broken = broken
            if _run_round(_new_pool(1), [first], cfg, video_dir, done, shutdown=True):
                done(BatchResult(first.key, SimVerdict(False, ERROR, "the worker process died (a crash in native code)",
                                                       first.pose)))
        suspects = broken


def _run_round(pool: Executor, items: list[BatchItem], cfg: ValidateConfig, video_dir: str | None,
               done: Callable[[BatchResult], None], shutdown: bool) -> list[BatchItem]:
    """Runs the items in ``pool``; returns those lost to a worker that died (the pool is then broken).
    Any other failure of the executor (a lost remote worker, a timeout) is that item's error verdict."""
    broken: list[BatchItem] = []
    try:
        futures: list[tuple[Future, BatchItem]] = []
        with held_interrupts():  # a spawned pool starts its workers as its first jobs come
            for k, it in enumerate(items):
                try:
                    futures.append((pool.submit(validate_item, it, cfg, video_dir), it))
                except BrokenProcessPool:  # a worker died while the rest were being submitted
                    broken += items[k:]
                    break
        for fut, it in futures:
            try:
                done(fut.result())
            except BrokenProcessPool:
                broken.append(it)
            except Exception as exc:  # noqa: BLE001 - the executor's failure, not the item's: keep the rest
                done(BatchResult(it.key, SimVerdict(False, ERROR, f"the executor failed on this item: "
                                                                  f"{type(exc).__name__}: {exc}", it.pose)))
    finally:
        if shutdown:
            pool.shutdown(wait=True, cancel_futures=True)
    return broken


def _new_pool(workers: int) -> ProcessPoolExecutor:
    # spawn: a worker must not inherit the parent's OpenGL context or MuJoCo threads.
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=quiet_worker)


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in key)
