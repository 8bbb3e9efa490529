"""Imagined tools in the robot check: how many of the tools the 2D judge accepts also press the button in sim.

The evaluation (``toolsynth eval``, ``learning.experiments.export_meshes``) writes every imagined
tool as ``meshes/<method>/<index>_<type>.obj`` with a sidecar ``<index>_<type>.json`` holding
``{"task": TaskSpec, "index": i, "verdict": Verdict}``: the 2D judge's verdict on the decoded
mesh's top-down silhouette and its proving pose (tool frame = the mesh's frame, metres). Each
2D-feasible tool is validated from that pose, with the same retries as the cross-check (after
the given pose fails, the best-ranked poses of the 2D pose set); its exact top-down footprint,
the union of the mesh's projected triangles, feeds the grasp choice and the retries.

    summary = run_imagined(ImaginedRun("docs/results/eval", out="docs/results"))

writes ``imagined_sim.json`` and ``imagined_sim.md`` (``validate.imagined_report``: per method x
type, 2D-feasible tools, sim successes, their share with a 95% Wilson interval, the sim's failure
reasons) and a few example rollout videos. A tool that cannot be validated (missing or degenerate mesh, unreadable sidecar)
gets an ``error`` verdict with its reason and counts as not pressed; the batch goes on.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sim.specs import Pose, TaskSpec
from validate.api import ValidateConfig, example_video
from validate.batch import BatchItem, BatchResult, run_batch
from validate.errors import ConfigError
from validate.imagined_report import write_imagined_report
from validate.verdict import ERROR, SimVerdict

#: A sidecar's file name: ``<index>_<type>.json`` next to ``<index>_<type>.obj``.
SIDECAR = re.compile(r"^(?P<index>\d+)_(?P<type>[A-Z])\.json$")
#: Methods listed first in reports and preferred for example videos (the paper's main method first).
METHOD_ORDER = ("task-driven", "task-unaware", "random-walk")


@dataclass(frozen=True)
class ImaginedRun:
    """A sim check of an evaluation's imagined tools.

    Attributes:
      meshes: the evaluation output folder (holding ``meshes/``), its ``meshes/`` folder, or one
        method's folder of sidecars.
      out: folder of ``imagined_sim.json`` and ``imagined_sim.md``.
      workers: worker processes (1 runs in this process).
      methods: the methods (sub-folders of ``meshes/``) to check; None: all.
      only_feasible: validate only the 2D-feasible tools (the share asked for); False also runs
        the 2D-infeasible ones (pose search) to count tools the 2D judge rejected but the arm uses.
      video_per_type: example videos per scenario type (at most ``max_videos`` in all).
      max_videos: example videos in all: a sim success and a sim failure when there are both.
      media: folder of the example videos (default ``out/imagined``).
      per_type: validate at most this many 2D-feasible tools per method x type (the first in
        index order: a sample; the share is then of the sample), None: all. Decoded meshes take
        about 0.5-3 s each on two cores (3 s when CoACD must remesh a non-manifold one).
    """

    meshes: str
    out: str = "imagined"
    workers: int = 1
    methods: tuple[str, ...] | None = None
    only_feasible: bool = True
    video_per_type: int = 1
    max_videos: int = 2
    media: str | None = None
    per_type: int | None = None

    def __post_init__(self) -> None:
        if self.per_type is not None and self.per_type < 1:
            raise ConfigError(f"--per-type must be >= 1 tool, got {self.per_type}")
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        if self.video_per_type < 0 or self.max_videos < 0:
            raise ConfigError(f"video_per_type and max_videos must be >= 0, got {self.video_per_type} and "
                              f"{self.max_videos}")
        if self.methods is not None and (isinstance(self.methods, str) or not self.methods):
            raise ConfigError(f"methods must be a non-empty tuple of method names or None, got {self.methods!r}")


@dataclass(frozen=True)
class Entry:
    """One imagined tool: where it is, its task and the 2D judge's verdict.

    Attributes:
      key: ``<method>/<index>_<type>``, unique over the run.
      method: the imagination method (folder name).
      scenario: scenario type ``A``..``E`` (from the file name).
      index: the task's index in the evaluated split.
      mesh: the OBJ path.
      task: the task (None when the sidecar could not be read).
      feasible_2d: the 2D judge's verdict.
      reason_2d: its reason.
      pose: its proving pose (tool frame to world; None when infeasible).
      problem: why this entry cannot be validated (unreadable sidecar, missing mesh), else None.
    """

    key: str
    method: str
    scenario: str
    index: int
    mesh: str
    task: TaskSpec | None
    feasible_2d: bool
    reason_2d: str
    pose: Pose | None
    problem: str | None = None

    def item(self) -> BatchItem:
        """The robot check's work item: the mesh from its 2D pose, with its top-down footprint."""
        return BatchItem(self.key, self.task, self.mesh, self.pose, mesh_footprint(self.mesh))


@dataclass(frozen=True)
class ImaginedRow:
    """An entry and its sim verdict (None when it was not run: 2D-infeasible, or beyond a per-type cap)."""

    entry: Entry
    sim: SimVerdict | None


def meshes_root(path: str | Path) -> tuple[Path, str | None]:
    """``(folder of method sub-folders, method)``: ``path/meshes``, ``path`` itself, or, for one method's
    folder of sidecars, its parent and that method's name (else None).

    Raises ``ConfigError`` naming the expected layout when none of these holds sidecars.
    """
    root = Path(path)
    if not root.is_dir():
        raise ConfigError(f"--imagined {str(root)!r} is not a folder; expected an evaluation output folder "
                          f"(toolsynth eval --out) or its meshes/ folder")
    if (root / "meshes").is_dir():
        root = root / "meshes"
    if _sidecars(root):  # a single method's folder
        return root.parent, root.name
    if any(_sidecars(d) for d in root.iterdir() if d.is_dir()):
        return root, None
    raise ConfigError(f"--imagined {str(path)!r} holds no imagined tools: expected meshes/<method>/<index>_<type>.json "
                      f"sidecars (with their .obj meshes) as toolsynth eval writes them")


def list_methods(root: Path) -> list[str]:
    """The method folders under ``root`` that hold sidecars, the paper's methods first."""
    found = [d.name for d in root.iterdir() if d.is_dir() and _sidecars(d)]
    return sorted(found, key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m))


def load_entries(path: str | Path, methods: Sequence[str] | None = None) -> list[Entry]:
    """Every imagined tool of the named methods (all when None), by method then index.

    A sidecar that cannot be read or a missing mesh gives an entry with ``problem`` set; an
    unknown method name raises ``ConfigError`` listing the valid ones.
    """
    root, only = meshes_root(path)
    available = list_methods(root)
    if methods is None and only is not None:
        methods = [only]
    if methods is not None:
        unknown = [m for m in methods if m not in available]
        if unknown:
            raise ConfigError(f"--methods: unknown method(s) {unknown} under {str(root)!r}; valid choices are "
                              f"{available}")
    chosen = list(methods) if methods is not None else available
    return [_entry(method, f) for method in chosen for f in _sidecars(root / method)]


def _sidecars(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted((f for f in folder.iterdir() if SIDECAR.match(f.name)), key=lambda f: int(f.name.split("_")[0]))


def _entry(method: str, sidecar: Path) -> Entry:
    m = SIDECAR.match(sidecar.name)
    assert m is not None
    scenario, index = m["type"], int(m["index"])
    mesh = sidecar.with_suffix(".obj")
    key = f"{method}/{sidecar.stem}"
    try:
        data = json.loads(sidecar.read_text())
        task = TaskSpec.from_dict(data["task"])
        verdict = data["verdict"]
        feasible = bool(verdict["feasible"])
        pose = None if verdict.get("pose") is None else Pose.from_dict(verdict["pose"])
        reason = str(verdict.get("reason", ""))
    except (OSError, ValueError, KeyError, TypeError) as exc:  # SpecError is a ValueError
        return Entry(key, method, scenario, index, str(mesh), None, False, "", None,
                     f"sidecar {str(sidecar)!r} unreadable: {type(exc).__name__}: {exc}; expected "
                     f'{{"task": TaskSpec, "index": i, "verdict": {{"feasible", "reason", "pose"}}}}')
    if task.scenario != scenario:
        return Entry(key, method, scenario, index, str(mesh), task, feasible, reason, pose,
                     f"sidecar {str(sidecar)!r}: task.scenario {task.scenario!r} does not match the file name's type "
                     f"{scenario!r}")
    problem = None if mesh.is_file() else f"mesh file {str(mesh)!r} is missing (the decoder gave no finite mesh)"
    return Entry(key, method, scenario, index, str(mesh), task, feasible, reason, pose, problem)


def mesh_footprint(mesh_path: str):
    """The mesh's exact top-down footprint [m] (tool frame): the union of its projected triangles.

    Of disconnected pieces the largest is kept (as ``validate.grasp.footprint_of_hulls`` does);
    None when the mesh cannot be read or projects to no area (the hulls' footprint is used then).
    """
    import shapely
    import trimesh

    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
        tri = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces)][:, :, :2]
    except Exception:  # noqa: BLE001 - the intake reports unreadable meshes with their reason
        return None
    if tri.size == 0 or not np.isfinite(tri).all():
        return None
    a, b = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    tri = tri[area > 1e-10]  # edge-on faces add nothing but slivers
    if len(tri) == 0:
        return None
    try:
        shape = shapely.union_all(shapely.polygons(tri))
    except shapely.errors.GEOSException:  # a topology failure on a pathological mesh: fall back to the hulls
        return None
    if shape.is_empty:
        return None
    if shape.geom_type == "MultiPolygon":
        shape = max(shape.geoms, key=lambda g: g.area)
    return shape if shape.geom_type == "Polygon" else None


def run_imagined(run: ImaginedRun, cfg: ValidateConfig | None = None, progress: bool = False,
                 command: str = "") -> dict:
    """Validates the imagined tools of an evaluation in sim and writes the report
    (``validate.imagined_report``); returns its summary: ``methods`` -> method -> type (and ``all``)
    -> counts, share, reasons.

    ``cfg`` defaults to the cross-check's: the 2D pose, then two ranked poses; ``command`` (the
    command line) is recorded in the report.
    """
    from tqdm import tqdm

    from validate.poses import PoseSearchConfig

    cfg = cfg or ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    t0 = time.perf_counter()
    root, _ = meshes_root(run.meshes)
    entries = load_entries(run.meshes, run.methods)
    chosen = entries_to_run(entries, run.only_feasible, run.per_type)
    todo = [e for e in entries if e.key in chosen and e.problem is None]
    items = [e.item() for e in todo]
    seen: Counter = Counter()
    bar = tqdm(total=len(items), desc="validate imagined", unit="tool", disable=not progress)

    def advance(result: BatchResult) -> None:
        seen[result.verdict.reason] += 1
        bar.update(1)
        bar.set_postfix(success=seen["success"], error=seen[ERROR], fail=sum(seen.values()) - seen["success"] - seen[ERROR])

    try:
        results = {r.key: r.verdict for r in run_batch(items, run.workers, cfg, progress=advance)}
    finally:
        bar.close()
    batch_s = time.perf_counter() - t0
    rows = []
    for e in entries:
        if e.problem is not None and (e.key in chosen or e.task is None):  # an unreadable sidecar, whatever it said
            rows.append(ImaginedRow(e, SimVerdict(False, ERROR, e.problem, e.pose)))
        else:
            rows.append(ImaginedRow(e, results.get(e.key)))
    rows = _videos(rows, cfg, run)
    meta = {"command": command or f"run_imagined({run})", "meshes": str(root),
            "methods": sorted({e.method for e in entries}, key=[e.method for e in entries].index),
            "imagined": len(entries), "run_in_sim": len(items), "workers": run.workers,
            "batch_wall_s": round(batch_s, 1), "run": asdict(run),
            "config": {"attempts": cfg.search.attempts, "retry_given_pose": cfg.search.retry_given_pose}}
    meta.update(_eval_meta(root.parent))
    return write_imagined_report(rows, run.out, meta)


def entries_to_run(entries: list[Entry], only_feasible: bool, per_type: int | None) -> set[str]:
    """Keys of the entries to validate: the 2D-feasible ones (and the others unless ``only_feasible``),
    at most ``per_type`` per method x type x 2D verdict, in index order."""
    count: Counter = Counter()
    keys = set()
    for e in entries:
        if only_feasible and not e.feasible_2d:
            continue
        cell = (e.method, e.scenario, e.feasible_2d)
        if per_type is None or count[cell] < per_type:
            count[cell] += 1
            keys.add(e.key)
    return keys


def _eval_meta(eval_dir: Path) -> dict:
    """The evaluation's checkpoints and size from its ``table1.json``, when it is there."""
    path = eval_dir / "table1.json"
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {"eval_table": str(path), "eval_checkpoints": table.get("checkpoints"),
            "eval_n_imagination": table.get("n_imagination")}


def _videos(rows: list[ImaginedRow], cfg: ValidateConfig, run: ImaginedRun) -> list[ImaginedRow]:
    """Renders example rollouts: first a sim success, then a sim failure (other types first), then any."""
    judged = [r for r in rows if r.sim is not None and r.sim.reason != ERROR and r.entry.feasible_2d]
    picked: list[ImaginedRow] = []
    per_type: Counter = Counter()
    for want in (True, False, None):
        for r in judged:
            if len(picked) >= run.max_videos:
                break
            if r in picked or per_type[r.entry.scenario] >= run.video_per_type:
                continue
            if want is not None and r.sim.success != want:
                continue
            picked.append(r)
            per_type[r.entry.scenario] += 1
            if want is not None:
                break
    media = run.media or os.path.join(run.out, "imagined")
    videos = {}
    for r in picked:
        e = r.entry
        path = os.path.join(media, f"{e.method}_{Path(e.mesh).stem}.mp4")
        video = example_video(e.key, e.task, e.mesh, e.pose, cfg, path, mesh_footprint(e.mesh), frames=True)
        if video:
            videos[e.key] = os.path.relpath(video, run.out)
    out = []
    for r in rows:
        if r.entry.key in videos:
            r = ImaginedRow(r.entry, dataclasses.replace(r.sim, video=videos[r.entry.key]))
        out.append(r)
    return out
