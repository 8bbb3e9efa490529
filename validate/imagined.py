"""Imagined tools in the robot check: how many of the tools the 2D judge accepts also press the button in sim.

The evaluation (``toolsynth eval``, ``learning.experiments.export_meshes``) writes every imagined
tool as ``meshes/<method>/<index>_<type>.obj`` with a sidecar ``<index>_<type>.json`` holding
``{"task": TaskSpec, "index": i, "verdict": Verdict}``: the 2D judge's verdict on the decoded
mesh's top-down silhouette and its proving pose (tool frame = the mesh's frame, metres). Each
2D-feasible tool is validated from that pose, with the same retries as the cross-check (after
the given pose fails, the best-ranked poses of the 2D pose set); its exact top-down footprint,
the union of the mesh's projected triangles, feeds the grasp choice and the retries.

    summary = run_imagined("docs/results/eval", "docs/results", workers=1)

writes ``imagined_sim.json`` and ``imagined_sim.md`` (per method x type: 2D-feasible tools, sim
successes, their share with a 95% Wilson interval, the sim's failure reasons) and a few example
rollout videos. A tool that cannot be validated (missing or degenerate mesh, unreadable sidecar)
gets an ``error`` verdict with its reason and counts as not pressed; the batch goes on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import statistics
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.dataset.store import write_text
from sim.specs import SCENARIO_TYPES, Pose, TaskSpec
from validate.api import ValidateConfig, run_tool
from validate.batch import BatchItem, BatchResult, run_batch
from validate.errors import ConfigError
from validate.report import meta_header, sim_dict, write_rows_json
from validate.verdict import ERROR, SimVerdict

#: A sidecar's file name: ``<index>_<type>.json`` next to ``<index>_<type>.obj``.
SIDECAR = re.compile(r"^(?P<index>\d+)_(?P<type>[A-Z])\.json$")
#: Methods listed first in reports and preferred for example videos (the paper's main method first).
METHOD_ORDER = ("task-driven", "task-unaware", "random-walk")
#: Report file names in ``out``.
JSON_NAME, MD_NAME = "imagined_sim.json", "imagined_sim.md"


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


def run_imagined(meshes_dir: str | Path, out_dir: str | Path, workers: int = 1, methods: Sequence[str] | None = None,
                 only_feasible: bool = True, video_per_type: int = 1, cfg: ValidateConfig | None = None,
                 progress: bool = False, command: str = "", max_videos: int = 2, media: str | None = None,
                 per_type: int | None = None) -> dict:
    """Validates the imagined tools of an evaluation in sim and writes the report; returns the summary.

    Args:
      meshes_dir: the evaluation output folder or its ``meshes/`` folder (see ``meshes_root``).
      out_dir: folder of ``imagined_sim.json`` and ``imagined_sim.md``.
      workers: worker processes (1 runs in this process).
      methods: method folders to check (None: all).
      only_feasible: validate only the 2D-feasible tools.
      video_per_type: example videos per scenario type (``max_videos`` in all).
      cfg: the validation config (default: the cross-check's: the 2D pose, then two ranked poses).
      progress: show a progress bar.
      command: the command line, recorded in the report.
      max_videos: example videos in all.
      media: folder of the videos (default ``out_dir/imagined``).
      per_type: at most this many 2D-feasible tools per method x type (None: all).

    Returns:
      The summary: ``methods`` -> method -> type (and ``all``) -> counts, share, reasons.
    """
    run = ImaginedRun(str(meshes_dir), str(out_dir), workers, None if methods is None else tuple(methods),
                      only_feasible, video_per_type, max_videos, media, per_type)
    return run_imagined_config(run, cfg, progress, command)


def run_imagined_config(run: ImaginedRun, cfg: ValidateConfig | None = None, progress: bool = False,
                        command: str = "") -> dict:
    """``run_imagined`` from an ``ImaginedRun``."""
    from tqdm import tqdm

    from validate.poses import PoseSearchConfig

    cfg = cfg or ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    t0 = time.perf_counter()
    root, _ = meshes_root(run.meshes)
    entries = load_entries(run.meshes, run.methods)
    chosen = _to_run(entries, run.only_feasible, run.per_type)
    todo = [e for e in entries if e.key in chosen and e.problem is None]
    items = [BatchItem(e.key, e.task, e.mesh, e.pose, mesh_footprint(e.mesh)) for e in todo]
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
        if e.key in chosen and e.problem is not None:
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


def _to_run(entries: list[Entry], only_feasible: bool, per_type: int | None) -> set[str]:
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
        try:
            v = run_tool(e.task, e.mesh, e.pose, cfg, video=path, footprint=mesh_footprint(e.mesh))
        except Exception as exc:  # noqa: BLE001 - a video is a by-product: never lose the report over it
            print(f"toolsynth validate: no video for {e.key}: {exc}", file=sys.stderr)
            continue
        if v.video:
            from validate.video import first_last_png

            first_last_png(v.video)
            videos[e.key] = os.path.relpath(v.video, run.out)
    out = []
    for r in rows:
        if r.entry.key in videos:
            r = ImaginedRow(r.entry, dataclasses.replace(r.sim, video=videos[r.entry.key]))
        out.append(r)
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float] | None:
    """The 95% Wilson score interval of a share ``k / n`` (None when n = 0)."""
    if n == 0:
        return None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize_imagined(rows: list[ImaginedRow]) -> dict:
    """Per method, per type and ``all``: counts, the share of 2D-feasible tools the arm pressed with, reasons.

    Keys per cell: ``imagined`` (tools), ``feasible_2d``, ``sim_run`` (2D-feasible tools run in
    sim: all of them unless a per-type cap drew a sample), ``validated`` (run without an error),
    ``errors``, ``sim_success``, ``share`` (sim successes / ``sim_run``; an error counts as a
    failure), ``share_ci95`` (Wilson), ``share_validated`` (sim successes / validated),
    ``success_2d_and_sim`` (``share`` x the 2D-feasible share of all imagined tools: Table 1's rate
    with the robot as a second judge), ``sim_reasons`` (the verdicts of the 2D-feasible tools run),
    ``infeasible_2d_run`` and ``sim_success_2d_infeasible`` (2D-infeasible tools run, when asked),
    ``seconds_per_tool``.
    """
    out: dict = {"methods": {}, "failures": [], "errors": []}
    methods = list(dict.fromkeys(r.entry.method for r in rows))
    for method in methods:
        mrows = [r for r in rows if r.entry.method == method]
        types = sorted({r.entry.scenario for r in mrows}, key=lambda t: SCENARIO_TYPES.index(t)
                       if t in SCENARIO_TYPES else len(SCENARIO_TYPES))
        out["methods"][method] = {t: _cell([r for r in mrows if t == "all" or r.entry.scenario == t])
                                  for t in types + ["all"]}
    for r in rows:
        e, s = r.entry, r.sim
        if s is None or s.success or not e.feasible_2d:
            continue
        item = {"key": e.key, "method": e.method, "type": e.scenario, "index": e.index, "reason": s.reason,
                "detail": s.detail, "video": s.video}
        out["errors" if s.reason == ERROR else "failures"].append(item)
    stages = sorted({k for r in rows if r.sim is not None for k in r.sim.stats if k.startswith("t_")})
    out["stage_median_s"] = {k: statistics.median([r.sim.stats[k] for r in rows if r.sim and k in r.sim.stats])
                             for k in stages}
    return out


def _cell(rows: list[ImaginedRow]) -> dict:
    feas = [r for r in rows if r.entry.feasible_2d]
    run = [r for r in feas if r.sim is not None]
    errors = sum(r.sim.reason == ERROR for r in run)
    ok = sum(r.sim.success for r in run)
    infeas_run = [r for r in rows if not r.entry.feasible_2d and r.sim is not None and r.sim.reason != ERROR]
    times = [r.sim.stats["total"] for r in rows if r.sim is not None and "total" in r.sim.stats]
    share = ok / len(run) if run else None
    return {
        "imagined": len(rows), "feasible_2d": len(feas), "sim_run": len(run), "validated": len(run) - errors,
        "errors": errors, "sim_success": ok, "share": share, "share_ci95": wilson(ok, len(run)),
        "share_validated": ok / (len(run) - errors) if len(run) > errors else None,
        "success_2d_and_sim": (0.0 if not feas else None if share is None else share * len(feas) / len(rows)),
        "sim_reasons": dict(Counter(r.sim.reason for r in run)),
        "infeasible_2d_run": len(infeas_run), "sim_success_2d_infeasible": sum(r.sim.success for r in infeas_run),
        "seconds_per_tool": ({"n": len(times), "median": statistics.median(times),
                              "p90": float(np.percentile(times, 90))} if times else {"n": 0}),
    }


def _pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def markdown_imagined(summary: dict, header: str = "", max_listed: int = 100) -> str:
    """The summary as Markdown: the share per method x type with the failure reasons, timings, failures, errors."""
    lines = ["# Imagined tools in the robot check", ""]
    if header:
        lines += [header.rstrip(), ""]
    lines += [("Of the imagined tools the 2D judge accepts (top-down silhouette, `learning.judge`), the share the "
              "JACO arm, holding the tool's CoACD hulls, presses the button with in MuJoCo from the 2D proving "
              "pose (then up to two ranked poses of the same pose set, as in the cross-check). An `error` (a mesh "
              "that cannot be taken in or decomposed) counts as a failure; *of validated* leaves errors out. "
              "*2D and sim*: the share of all imagined tools that pass both checks (Table 1's rate with the robot "
              "as a second judge). *run*: 2D-feasible tools run in sim (fewer than 2D-feasible when a per-type "
              "cap drew a sample). Intervals: 95% Wilson."), "",
              ("| method | type | imagined | 2D-feasible | run | sim success | share | 95% CI | of validated | "
               "2D and sim | sim failures |"), "|---|---|---|---|---|---|---|---|---|---|---|"]
    for method, types in summary["methods"].items():
        for t, c in types.items():
            name = "**all**" if t == "all" else t
            ci = "" if c["share_ci95"] is None else f"{100 * c['share_ci95'][0]:.0f}-{100 * c['share_ci95'][1]:.0f}%"
            fails = ", ".join(f"{k} {v}" for k, v in sorted(c["sim_reasons"].items(), key=lambda kv: -kv[1])
                              if k != "success")
            lines.append(f"| {method} | {name} | {c['imagined']} | {c['feasible_2d']} | {c['sim_run']} | "
                         f"{c['sim_success']} | {_pct(c['share'])} | {ci} | {_pct(c['share_validated'])} | "
                         f"{_pct(c['success_2d_and_sim'])} | {fails} |")
    if any(c["infeasible_2d_run"] for types in summary["methods"].values() for c in types.values()):
        lines += ["", "## 2D-infeasible tools run in sim (pose search)", "", "| method | type | run | sim success |",
                  "|---|---|---|---|"]
        for method, types in summary["methods"].items():
            for t, c in types.items():
                lines.append(f"| {method} | {t} | {c['infeasible_2d_run']} | {c['sim_success_2d_infeasible']} |")
    times = [(m, c["all"]["seconds_per_tool"]) for m, c in summary["methods"].items()]
    if any(s["n"] for _, s in times):
        lines += ["", "## Seconds per tool (intake + CoACD + scene + IK + rollout; every pose tried)", "",
                  "| method | n | median | p90 |", "|---|---|---|---|"]
        lines += [f"| {m} | {s['n']} | {s['median']:.2f} | {s['p90']:.2f} |" for m, s in times if s["n"]]
        if summary.get("stage_median_s"):
            lines += ["", "Median per stage [s]: " + ", ".join(f"{k[2:]} {v:.3f}"
                                                              for k, v in summary["stage_median_s"].items())]
    videos = [(r["key"], r["video"]) for r in summary.get("rows", []) if r.get("video")]
    if videos:
        lines += ["", "## Example rollouts", ""] + [f"- `{k}`: [video]({v})" for k, v in videos]
    for title, key in (("2D-feasible tools the arm failed with", "failures"), ("Errors", "errors")):
        items = summary[key]
        lines += ["", f"## {title}: {len(items)}", ""]
        for d in items[:max_listed]:
            video = f" [video]({d['video']})" if d.get("video") else ""
            lines.append(f"- `{d['key']}` ({d['type']}): {d['reason']}: {d['detail']}{video}")
        if len(items) > max_listed:
            lines.append(f"- ... {len(items) - max_listed} more in {JSON_NAME}")
    return "\n".join(lines) + "\n"


def write_imagined_report(rows: list[ImaginedRow], out_dir: str, meta: dict | None = None) -> dict:
    """Writes ``imagined_sim.json`` (meta, summary, one row per tool) and ``imagined_sim.md``; returns the summary."""
    summary = summarize_imagined(rows)
    meta = meta or {}
    os.makedirs(out_dir, exist_ok=True)
    row_dicts = [_row_dict(r) for r in rows]
    write_rows_json(os.path.join(out_dir, JSON_NAME), {"meta": meta, **summary}, row_dicts)
    write_text(os.path.join(out_dir, MD_NAME), markdown_imagined({**summary, "rows": row_dicts}, header=meta_header(meta)))
    return summary


def _row_dict(r: ImaginedRow) -> dict:
    e = r.entry
    d: dict[str, Any] = {"key": e.key, "method": e.method, "type": e.scenario, "index": e.index,
                         "feasible_2d": e.feasible_2d, "reason_2d": e.reason_2d,
                         "pose_2d": None if e.pose is None else e.pose.to_dict()}
    if r.sim is not None:
        d["sim"] = sim_dict(r.sim)
        d["video"] = r.sim.video
    return d
