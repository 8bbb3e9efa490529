"""Building a dataset split: sampling, labelling with the 2D check, rendering, writing shards.

The work is cut into independent units (a block of library tools to render, a block of tasks
to sample and label). A unit is a pure function of the build configuration and its index
range, so units run in any order, on any worker process, and a killed build resumes by
running only the units whose shard is not complete. A distributed executor can take the
same ``units()`` / ``run_unit()`` pair unchanged.

Determinism: library tool j is drawn from ``default_rng([seed, split_id, 0, j])`` and task i
from ``default_rng([seed, split_id, 1, i])``; nothing depends on the worker count.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from functools import cache, cached_property
from pathlib import Path

import numpy as np

from sim.dataset import store
from sim.dataset.splits import SplitDef, get_split
from sim.errors import DatasetError, SpecError
from sim.feasibility import CheckConfig, check
from sim.scenarios import HOOK_ONLY, SAMPLER_VERSION, SAMPLER_VERSIONS, sample_task, sample_tool
from sim.specs import SCENARIO_TYPES, TaskSpec, ToolSpec, dumps
from sim.workers import held_interrupts, quiet_worker

log = logging.getLogger(__name__)

#: Task resamples before a unit gives up on finding tools with the wanted labels.
MAX_TASK_ATTEMPTS = 60


@dataclass(frozen=True)
class BuildConfig:
    """``toolsynth data build`` options.

    Attributes:
      split: which split to build (sizes and types: the README's dataset table; toolsynth data
        build --split all builds every split in turn).
      out: dataset root; the split is written to ``out/<split>/``.
      n: number of tasks, a multiple of the split's types (x 2 labels for train and val, which are
        exactly balanced) (default: the paper's size for the split; with --split all, every split's).
      seed: base seed of every draw.
      workers: worker processes (1 runs in this process).
      library: unique tools rendered for the split (default: the split's, at most max(120, 4 per task)).
      shard_size: tasks per task shard.
      tool_shard_size: tools per tool shard.
      sampler_version: which version of the task samplers draws the tasks
        (``sim.scenarios.SAMPLER_VERSIONS``; tools are the same in every version).
    """

    split: str
    out: Path
    n: int | None = None
    seed: int = 0
    workers: int = 1
    library: int | None = None
    shard_size: int = 500
    tool_shard_size: int = 200
    sampler_version: int = SAMPLER_VERSION

    def __post_init__(self) -> None:
        sd = get_split(self.split)
        object.__setattr__(self, "out", Path(self.out))
        n = sd.n_default if self.n is None else self.n
        if not isinstance(n, int) or n <= 0:
            raise SpecError(f"--n must be a positive integer number of tasks, got {self.n!r}")
        if n % sd.unit:
            raise SpecError(f"--n {n} must be a multiple of {sd.unit} for split {self.split} "
                            f"({len(sd.types)} types{' x 2 labels' if sd.mode == 'pair' else ''}, exactly balanced)")
        object.__setattr__(self, "n", n)
        lib = min(sd.library, max(120, 4 * n)) if self.library is None else self.library
        if not isinstance(lib, int) or lib < 3:
            raise SpecError(f"--library must be an integer >= 3 tools, got {self.library!r}")
        object.__setattr__(self, "library", lib)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise SpecError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.workers, int) or self.workers < 1:
            raise SpecError(f"--workers must be >= 1, got {self.workers!r}")
        for name in ("shard_size", "tool_shard_size"):
            if getattr(self, name) < 1:
                raise SpecError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)!r}")
        if self.sampler_version not in SAMPLER_VERSIONS:
            raise SpecError(f"--sampler-version must be one of {list(SAMPLER_VERSIONS)}, got {self.sampler_version!r}")

    @property
    def split_def(self) -> SplitDef:
        return get_split(self.split)

    @property
    def split_dir(self) -> Path:
        return self.out / self.split

    def identity(self) -> dict:
        """Everything that determines the content (not the worker count): the settings, the split's
        types, digests of what the samplers draw (``sampler_digest``), of how the 2D check labels
        it (``labels_digest``) and of how it is rendered (``render_digest``), and the versions of
        the libraries that render and judge, so that a build is not resumed by code that would
        fill the rest of it differently."""
        from toolsynth.version import library_versions

        d = asdict(self)
        d.pop("workers")
        d.pop("out")
        d["format_version"] = store.FORMAT_VERSION
        d["types"] = "".join(self.split_def.types)
        d["samplers"] = sampler_digest(self.sampler_version, self.split_def.types)
        d["labels"] = labels_digest(self.sampler_version, self.split_def.types)
        d["renders"] = render_digest(self.sampler_version, self.split_def.types)
        d["libraries"] = {pkg: version for pkg, version in library_versions().items() if pkg in RENDER_LIBRARIES}
        return d


#: The libraries whose versions a build records (``BuildConfig.identity``): MuJoCo renders the
#: images, shapely computes the 2D check.
RENDER_LIBRARIES = ("mujoco", "shapely")
#: Identity fields recorded only since a later version of the code: a build that lacks them is
#: taken to match (and gets them written back), so older builds resume.
LATER_FIELDS = ("types", "samplers", "labels", "libraries", "renders")


def _draws(version: int, types: tuple[str, ...]) -> tuple[list[ToolSpec], dict[str, list[TaskSpec]]]:
    """The fixed-seed draws the build digests are taken over: 32 tools, 8 tasks per type."""
    tools = [sample_tool(np.random.default_rng([0, j])) for j in range(32)]
    return tools, {t: [sample_task(t, np.random.default_rng([1, k]), version) for k in range(8)] for t in types}


@cache
def labels_digest(version: int, types: tuple[str, ...]) -> str:
    """SHA-256 (first 16 hex digits) of the 2D check's verdicts (feasible, reason, proving pose) on
    the draws of ``sampler_digest``, each task with 4 of the tools (0.4 s): a change to the check
    or to the tools' footprints changes it unless it leaves all of those verdicts as they were."""
    from models.tools import footprint

    tools, tasks = _draws(version, types)
    h = hashlib.sha256()
    for t in types:
        for k, task in enumerate(tasks[t]):
            for j in range(4):
                v = check(task, footprint(tools[(4 * k + j) % len(tools)]), CheckConfig())
                h.update(json.dumps({"feasible": v.feasible, "reason": v.reason,
                                     "pose": None if v.pose is None else v.pose.to_dict()}, sort_keys=True).encode())
    return h.hexdigest()[:16]


@cache
def render_digest(version: int, types: tuple[str, ...]) -> str:
    """SHA-256 (first 16 hex digits) of the images the build's renderers make of the first tool of
    the draws of ``sampler_digest`` (its 13 views and silhouettes) and of each type's first task: a
    change to the meshes, textures, cameras or renderer, or to the GL library beneath MuJoCo,
    changes it unless those images stay as they were."""
    from models.tools import tool_mesh
    from sim.render import TaskRenderer, render_tool_views

    tools, tasks = _draws(version, types)
    h = hashlib.sha256()
    for images in render_tool_views(tool_mesh(tools[0]), tools[0].texture):
        h.update(np.ascontiguousarray(images).tobytes())
    renderer = TaskRenderer()
    try:
        for t in types:
            h.update(np.ascontiguousarray(renderer.render(tasks[t][0])).tobytes())
    finally:
        renderer.close()
    return h.hexdigest()[:16]


@cache
def sampler_digest(version: int, types: tuple[str, ...]) -> str:
    """SHA-256 (first 16 hex digits) of the specs that ``sample_tool`` and the task samplers of
    ``version`` for ``types`` draw from fixed seeds (32 tools, 8 tasks per type): a change to the
    samplers' code or ranges changes it unless it leaves all of those draws as they were."""
    tools, tasks = _draws(version, types)
    h = hashlib.sha256()
    for tool in tools:
        h.update(dumps(tool).encode())
    for t in types:
        for task in tasks[t]:
            h.update(dumps(task).encode())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Unit:
    kind: str  # "tools" or "tasks"
    index: int
    start: int
    stop: int

    @property
    def filename(self) -> str:
        return f"{self.kind}-{self.index:04d}.h5"


def units(cfg: BuildConfig) -> list[Unit]:
    out = []
    for k, a in enumerate(range(0, cfg.library, cfg.tool_shard_size)):
        out.append(Unit("tools", k, a, min(a + cfg.tool_shard_size, cfg.library)))
    for k, a in enumerate(range(0, cfg.n, cfg.shard_size)):
        out.append(Unit("tasks", k, a, min(a + cfg.shard_size, cfg.n)))
    return out


def library_tool(cfg: BuildConfig, j: int) -> ToolSpec:
    return sample_tool(np.random.default_rng([cfg.seed, cfg.split_def.split_id, 0, j]))


@dataclass
class _Library:
    cfg: BuildConfig
    specs: list[ToolSpec] = field(init=False)

    def __post_init__(self) -> None:
        self.specs = [library_tool(self.cfg, j) for j in range(self.cfg.library)]

    @cached_property
    def footprints(self) -> list:
        from models.tools import footprint

        return [footprint(t) for t in self.specs]


def _search(task: TaskSpec, lib: _Library, order: np.ndarray, want: tuple[bool, ...],
            ccfg: CheckConfig) -> tuple[list[int], list] | None:
    """Tool ids (in ``want`` order) whose verdicts match ``want``, scanning ``order``."""
    slots: list[int | None] = [None] * len(want)
    verdicts: list = [None] * len(want)
    for j in order:
        open_slots = [s for s, w in enumerate(want) if slots[s] is None]
        if not open_slots:
            break
        need = {want[s] for s in open_slots}
        if need == {True} and task.scenario in HOOK_ONLY and lib.specs[j].kind == "stick":
            continue
        v = check(task, lib.footprints[j], ccfg)
        for s in open_slots:
            if want[s] == v.feasible:
                slots[s], verdicts[s] = int(j), v
                break
    if any(s is None for s in slots):
        return None
    return slots, verdicts  # type: ignore[return-value]


def make_task(cfg: BuildConfig, lib: _Library, i: int, ccfg: CheckConfig = CheckConfig()) -> dict:
    """Samples task i and its tools with the wanted labels; returns the record (no image)."""
    sd = cfg.split_def
    rng = np.random.default_rng([cfg.seed, sd.split_id, 1, i])
    scenario = sd.types[i % len(sd.types)]
    k = i // len(sd.types)
    if sd.mode == "pair":
        want: tuple[bool, ...] = (k % 2 == 0,)
    elif sd.mode == "selection":
        want = tuple(s == k % 3 for s in range(3))
    else:  # imagination: an infeasible warm start, plus a feasible library tool proving the task solvable
        want = (False, True)
    for _ in range(MAX_TASK_ATTEMPTS):
        task = sample_task(scenario, rng, cfg.sampler_version)
        found = _search(task, lib, rng.permutation(cfg.library), want, ccfg)
        if found is not None:
            break
    else:
        raise DatasetError(f"task {i} ({scenario}): no tools with labels {want} in a library of {cfg.library} "
                           f"after {MAX_TASK_ATTEMPTS} tasks; use a larger --library, after deleting {cfg.split_dir} "
                           "(a split keeps the settings it was started with) or in another --out")
    ids, verdicts = found
    solvable = -1
    if sd.mode == "imagination":
        solvable, ids, verdicts = ids[1], ids[:1], verdicts[:1]
    return {"index": i, "scenario": SCENARIO_TYPES.index(scenario), "task": task, "tool_ids": ids,
            "labels": [int(v.feasible) for v in verdicts], "verdicts": verdicts, "solvable_with": solvable,
            "seed": [cfg.seed, sd.split_id, 1, i]}


_WORKER: dict = {}


def run_unit(cfg: BuildConfig, unit: Unit) -> tuple[Unit, int]:
    """Builds one shard; returns (unit, images rendered)."""
    path = cfg.split_dir / unit.filename
    from toolsynth.version import code_version

    attrs = {"split": cfg.split, "seed": cfg.seed, "kind": unit.kind, "start": unit.start, "stop": unit.stop,
             "code_version": code_version(), "config": json.dumps(cfg.identity(), sort_keys=True)}
    if unit.kind == "tools":
        from models.tools import tool_mesh
        from sim.render import render_tool_views

        specs = [library_tool(cfg, j) for j in range(unit.start, unit.stop)]
        views = [render_tool_views(tool_mesh(t), t.texture) for t in specs]
        arrays = {"rgb": np.stack([v[0] for v in views]), "sil": np.stack([v[1] for v in views]).astype(np.uint8),
                  "tool_id": np.arange(unit.start, unit.stop, dtype=np.int32)}
        strings = {"spec": [dumps(t) for t in specs]}
        s = arrays["rgb"].shape
        store.write_shard(path, arrays, strings, attrs, chunks={"rgb": (1, 1, *s[2:]), "sil": (1, 1, *s[2:4])})
        return unit, 2 * s[0] * s[1]
    from sim.render import TaskRenderer

    if "lib" not in _WORKER or _WORKER["lib"].cfg != cfg:
        _WORKER["lib"] = _Library(cfg)
    if "renderer" not in _WORKER:
        _WORKER["renderer"] = TaskRenderer()
    lib, renderer = _WORKER["lib"], _WORKER["renderer"]
    recs = [make_task(cfg, lib, i) for i in range(unit.start, unit.stop)]
    images = np.stack([renderer.render(r["task"]) for r in recs])
    arrays = {
        "index": np.array([r["index"] for r in recs], dtype=np.int64),
        "scenario": np.array([r["scenario"] for r in recs], dtype=np.int8),
        "tool_ids": np.array([r["tool_ids"] for r in recs], dtype=np.int32),
        "labels": np.array([r["labels"] for r in recs], dtype=np.int8),
        "solvable_with": np.array([r["solvable_with"] for r in recs], dtype=np.int32),
        "task_image": images,
    }
    strings = {
        "task": [dumps(r["task"]) for r in recs],
        "verdicts": [json.dumps([v.to_dict() for v in r["verdicts"]], sort_keys=True) for r in recs],
        "seed": [json.dumps(r["seed"]) for r in recs],
    }
    store.write_shard(path, arrays, strings, attrs, chunks={"task_image": (1, *images.shape[1:])})
    return unit, len(recs)


def _run_unit_star(args: tuple[BuildConfig, Unit]) -> tuple[Unit, int]:
    return run_unit(*args)


def _prepare_dir(cfg: BuildConfig) -> None:
    d = cfg.split_dir
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / ".write-test.tmp"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise DatasetError(f"--out {cfg.out}: cannot write to {d} ({exc.strerror or exc})") from exc
    ident = d / "build.json"
    if ident.exists():
        try:
            old = json.loads(ident.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{ident}: unreadable ({exc}); delete {d} to build it anew, "
                               f"or use another --out") from exc
        if not isinstance(old, dict):
            raise DatasetError(f"{ident}: expected a JSON object of build settings, got {type(old).__name__}; "
                               f"delete {d} to build it anew, or use another --out")
        new = cfg.identity()
        unrecorded = [key for key in LATER_FIELDS if key not in old]
        old = _upgraded(old, new)
        if old != new:
            diff = ", ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now"
                             for k in sorted(set(new) | set(old)) if old.get(k) != new.get(k))
            raise DatasetError(f"{d} holds a build with different settings ({diff}); use another --out or delete {d}")
        if unrecorded:  # recorded from now on, so later code is checked against this code's samplers
            store.write_json(ident, new, sort_keys=True)
    else:
        store.write_json(ident, cfg.identity(), sort_keys=True)
    for tmp in [*d.glob("*.tmp"), *d.glob(".*.tmp*")]:  # temporaries left by a kill (older builds: *.tmp)
        tmp.unlink()


def _upgraded(recorded: dict, identity: dict) -> dict:
    """A build's recorded identity with the fields it predates: builds from before the sampler
    version were version 1, and those from before a ``LATER_FIELDS`` field are taken to match."""
    return {"sampler_version": 1, **recorded, **{key: identity[key] for key in LATER_FIELDS if key not in recorded}}


def _other_build(path: Path, identity: dict) -> str | None:
    """Why a complete shard is not of the build ``identity`` (a shard left by a build with other
    settings, its ``build.json`` deleted since), or None; fields it predates are taken to match."""
    import h5py

    with h5py.File(path, "r") as f:
        try:
            recorded = json.loads(f.attrs.get("config", "{}"))
        except (TypeError, UnicodeDecodeError, json.JSONDecodeError):
            recorded = None
    if not isinstance(recorded, dict):
        return "its recorded settings are unreadable"
    recorded = _upgraded(recorded, identity)
    diff = sorted(k for k in set(recorded) | set(identity) if recorded.get(k) != identity.get(k))
    return f"built with other settings ({', '.join(diff)})" if diff else None


def build(cfg: BuildConfig, progress: bool = True) -> dict:
    """Builds (or resumes) a split and returns its manifest, with ``build_stats`` for this run."""
    from tqdm import tqdm

    _prepare_dir(cfg)
    d = cfg.split_dir
    all_units = units(cfg)
    pending = []
    identity = cfg.identity()
    for u in all_units:
        why = store.shard_status(d / u.filename, u.stop - u.start) or _other_build(d / u.filename, identity)
        if why is not None:
            if why != "missing":
                log.warning("%s: %s, rebuilding it", d / u.filename, why)
                (d / u.filename).unlink(missing_ok=True)
            pending.append(u)
    t0 = time.perf_counter()
    images = 0
    if pending:
        # a finished split being repaired is unfinished until its manifest is written again
        (d / store.MANIFEST).unlink(missing_ok=True)
        total = sum(u.stop - u.start for u in pending)
        bar = tqdm(total=total, desc=f"{cfg.split}: tools+tasks", unit="item", disable=not progress)
        work = [(cfg, u) for u in pending]
        if cfg.workers == 1:
            results = map(_run_unit_star, work)
            pool = None
        else:
            with held_interrupts():
                pool = mp.get_context("spawn").Pool(min(cfg.workers, len(work)), initializer=quiet_worker)
            results = pool.imap_unordered(_run_unit_star, work)
        try:
            for u, n_img in results:
                images += n_img if u.kind == "tools" else 0
                images += (u.stop - u.start) if u.kind == "tasks" else 0
                bar.update(u.stop - u.start)
        finally:
            bar.close()
            if pool is not None:
                pool.terminate()
                pool.join()
    wall = time.perf_counter() - t0
    manifest = write_manifest(cfg)
    manifest["build_stats"] = {"wall_s": wall, "images": images, "units_built": len(pending),
                               "units_total": len(all_units), "workers": cfg.workers}
    return manifest


def write_manifest(cfg: BuildConfig) -> dict:
    import h5py

    from toolsynth.version import code_version

    d = cfg.split_dir
    shards = []
    for u in units(cfg):
        with h5py.File(d / u.filename, "r") as f:
            shards.append({"file": u.filename, "kind": u.kind, "start": u.start, "stop": u.stop,
                           "digest": str(f.attrs["digest"])})
    size = sum((d / s["file"]).stat().st_size for s in shards)
    manifest = {
        "format_version": store.FORMAT_VERSION, "split": cfg.split, "mode": cfg.split_def.mode,
        "types": list(cfg.split_def.types), "n_tasks": cfg.n, "library": cfg.library,
        "tools_per_task": cfg.split_def.tools_per_task, "seed": cfg.seed, "config": cfg.identity(),
        "shards": shards, "fingerprint": store.fingerprint(cfg.split, [s["digest"] for s in shards]),
        "code_version": code_version(), "bytes": size,
    }
    store.write_json(d / store.MANIFEST, manifest, sort_keys=True)
    return manifest
