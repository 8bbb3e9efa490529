"""Judging a decoded mesh as the paper does: render it top-down at metric scale, check the silhouette.

A decoded mesh is first screened for defects that make it no tool at all (non-finite vertices,
collapse to a point or a sliver, folded-over faces, i.e. self-intersection of the deformed
template); such a mesh is infeasible with that reason. Otherwise MuJoCo's renderer draws it
from the top-down tool camera (0.75 m across, ``JUDGE_SIZE`` px), the silhouette becomes a
polygon (``sim.silhouette``) and the 2D check of ``sim.feasibility`` judges it, exactly as the
dataset's tools are judged. No exception escapes: a failure becomes an infeasible verdict
with its reason, so one bad mesh never stops a batch.

``judge_meshes`` judges many meshes, optionally in worker processes (``judge_workers``): the same
verdicts in the same order for any number of workers, since each mesh is judged on its own.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from itertools import pairwise

import numpy as np
import trimesh

from learning.errors import LearningError
from sim.errors import RenderError
from sim.feasibility import CheckConfig, check
from sim.specs import TaskSpec, Verdict
from sim.workers import held_interrupts, quiet_worker

#: Judge resolution [px]: 1.5 mm per pixel over 0.75 m. On 2,000 validation pairs the check on a
#: silhouette agrees with the check on the exact polygon for 98.1% at the dataset's 128 px, 98.6%
#: at 256 px and 99.2% at 512 px (docs/results/silhouette_agreement.json).
JUDGE_SIZE = 512
MIN_EXTENT = 0.01  # [m] a tool smaller than 1 cm in its largest dimension has collapsed
MAX_FOLDED = 0.10  # share of faces whose normal flipped relative to the template


def mesh_defect(vertices: np.ndarray, faces: np.ndarray, template_vertices: np.ndarray | None = None) -> str | None:
    """Why the mesh is no usable tool, or None.

    Folding is measured against the template: a face whose normal turns by more than 90° from
    the template's has folded over its neighbours (a local self-intersection).
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        return f"not a triangle mesh (vertices {v.shape}, faces {f.shape})"
    if not np.isfinite(v).all():
        return "non-finite vertices"
    extent = v.max(axis=0) - v.min(axis=0)
    if extent.max() < MIN_EXTENT:
        return f"collapsed (largest extent {extent.max() * 1000:.1f} mm)"
    if np.sort(extent)[1] < 1e-4:
        return "collapsed to a line"
    if template_vertices is not None:
        t = np.asarray(template_vertices, dtype=float)
        n_now = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n_tpl = np.cross(t[f[:, 1]] - t[f[:, 0]], t[f[:, 2]] - t[f[:, 0]])
        folded = float(((n_now * n_tpl).sum(axis=1) < 0).mean())
        if folded > MAX_FOLDED:
            return f"self-intersecting ({100 * folded:.0f}% of faces folded over)"
    return None


_RENDERERS: dict = {}  # (faces, size) -> MeshViews, one per template in this process


def topdown_polygon(vertices: np.ndarray, faces: np.ndarray, size: int = JUDGE_SIZE,
                    template_vertices: np.ndarray | None = None):
    """The mesh's top-down silhouette as a polygon in the tool frame [m] (MuJoCo render).

    With ``template_vertices`` (the decoder's template, same faces) the model compiled for the
    template is kept and re-used for every later mesh of that template
    (``sim.render.MeshViews``, the same pixels at a fifth of the time).
    """
    from sim.render import MeshViews, render_topdown_silhouette
    from sim.silhouette import mask_to_polygon

    f = np.asarray(faces)
    key = (f.tobytes(), f.shape, size)
    if template_vertices is not None and key not in _RENDERERS:
        try:
            template = trimesh.Trimesh(np.asarray(template_vertices, dtype=float), f, process=False)
            _RENDERERS[key] = MeshViews(template, size)
        except RenderError:  # the compiler changed this template's topology: compile per mesh
            _RENDERERS[key] = None
    renderer = _RENDERERS.get(key) if template_vertices is not None else None
    if renderer is None:
        mesh = trimesh.Trimesh(np.asarray(vertices, dtype=float), f, process=False)
        return mask_to_polygon(render_topdown_silhouette(mesh, size))
    return mask_to_polygon(renderer(vertices))


def judge_mesh(task: TaskSpec, vertices: np.ndarray, faces: np.ndarray, template_vertices: np.ndarray | None = None,
               size: int = JUDGE_SIZE, cfg: CheckConfig = CheckConfig()) -> tuple[Verdict, object]:
    """(verdict, polygon or None) for a decoded mesh on a task; never raises."""
    defect = mesh_defect(vertices, faces, template_vertices)
    if defect is not None:
        return Verdict(False, f"degenerate mesh: {defect}"), None
    try:
        poly = topdown_polygon(vertices, faces, size, template_vertices)
    except Exception as exc:  # noqa: BLE001 -- a render failure judges this mesh, not the batch
        return Verdict(False, f"could not render the mesh: {exc}"), None
    if poly.is_empty:
        return Verdict(False, "empty top-down silhouette"), poly
    return check(task, poly, cfg), poly


@contextmanager
def judge_workers(workers: int) -> Iterator[Executor | None]:
    """A pool of ``workers`` processes for ``judge_meshes`` and ``parallel_map`` while the block
    runs (None for 1: judge here). Spawned, so no worker inherits this process's OpenGL context
    or torch threads."""
    if workers < 1:
        raise LearningError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        yield None
        return
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=quiet_worker) as pool:
        yield pool


def parallel_map(fn: Callable, items: Sequence, executor: Executor | None = None, chunks: int = 16) -> list:
    """[fn(*item) for item in items], split into contiguous chunks over ``executor``'s workers.

    ``fn`` must be a module-level function. A chunk whose worker died (a crash in native code)
    is run again here, so one crash costs time, never the batch (the pool stays broken: later
    calls run here).
    """
    items = list(items)
    if executor is None or len(items) < 2:
        return [fn(*it) for it in items]
    bounds = np.linspace(0, len(items), min(len(items), chunks) + 1).astype(int)
    parts = [items[a:b] for a, b in pairwise(bounds)]
    try:
        with held_interrupts():  # a spawned pool starts its workers as its first jobs come
            futures = [executor.submit(_run_chunk, fn, c) for c in parts]
    except BrokenProcessPool:  # an earlier crash left the pool unusable
        return _run_chunk(fn, items)
    out: list = []
    for fut, chunk in zip(futures, parts):
        try:
            out += fut.result()
        except BrokenProcessPool:
            out += _run_chunk(fn, chunk)
    return out


def _run_chunk(fn: Callable, chunk: list) -> list:
    return [fn(*it) for it in chunk]


def judge_meshes(tasks: Sequence[TaskSpec], vertices: np.ndarray, faces: np.ndarray,
                 template_vertices: np.ndarray | None = None, executor: Executor | None = None) -> list:
    """``judge_mesh`` of every (task, mesh) pair, in order; over ``executor``'s workers if given."""
    if len(tasks) != len(vertices):
        raise LearningError(f"{len(tasks)} tasks for {len(vertices)} meshes")
    f = np.asarray(faces)
    return parallel_map(judge_mesh, [(t, np.asarray(v), f, template_vertices) for t, v in zip(tasks, vertices)],
                        executor)
