"""The cross-check over a dataset split: balanced pairs, a batch with a progress bar, the report, and the
disagreement cases saved for inspection (task and tool specs, both verdicts, a rollout video).

    run_dataset(DatasetRun(data="data", split="val", n=1000, out="docs/results"), ValidateConfig())

Videos are rendered only for disagreements (up to ``videos_per_category`` of each category) and for
``examples`` agreeing pairs of different outcomes; each is a deterministic re-run of the pair with
a recorder attached, so the batch itself renders nothing.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass

from sim.dataset.store import write_json
from sim.specs import SCENARIO_TYPES
from validate.api import ValidateConfig, example_video
from validate.batch import BatchResult, run_batch
from validate.crosscheck import CrossRow, category, write_report
from validate.dataset import Pair, open_split, select_pairs, split_dir
from validate.errors import ConfigError
from validate.verdict import ERROR, SimVerdict


@dataclass(frozen=True)
class DatasetRun:
    """A cross-check over a dataset split.

    Attributes:
      data: the dataset root (or the split folder itself).
      split: the split's name under ``data`` (None: ``data`` is the split folder).
      n: pairs, balanced over types x 2D labels (first ones in index order).
      types: scenario types to include.
      workers: worker processes (1 runs in this process).
      out: folder of ``crosscheck.json`` and ``crosscheck.md``.
      media: folder of ``disagreements/`` and ``examples/`` (default: ``out``).
      examples: agreeing pairs rendered as examples (first of each distinct outcome).
      videos_per_category: disagreement videos per category; every disagreement gets its JSON.
      notes: a Markdown file appended to ``crosscheck.md`` (the analysis of the disagreements).
    """

    data: str
    split: str | None = None
    n: int = 100
    types: str = "".join(SCENARIO_TYPES)
    workers: int = 1
    out: str = "crosscheck"
    media: str | None = None
    examples: int = 3
    videos_per_category: int = 5
    notes: str | None = None

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ConfigError(f"--n must be >= 1 pair, got {self.n}")
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        if self.examples < 0 or self.videos_per_category < 0:
            raise ConfigError(f"--examples and --videos-per-category must be >= 0, got {self.examples} and "
                              f"{self.videos_per_category}")
        if self.notes is not None and not os.path.isfile(self.notes):
            raise ConfigError(f"--notes {self.notes!r}: no such file")


def run_dataset(run: DatasetRun, cfg: ValidateConfig | None = None, progress: bool = True,
                command: str = "") -> dict:
    """Validates the selected pairs, writes the report and the disagreement cases; returns the summary.

    ``command`` (the command line that ran it) is recorded in the report.
    """
    from tqdm import tqdm

    cfg = cfg or ValidateConfig()
    t0 = time.perf_counter()
    sdir = split_dir(run.data, run.split)
    reader = open_split(sdir)
    pairs, short = select_pairs(reader, run.n, run.types)
    if short:
        print(f"toolsynth validate: {sdir} has too few pairs for a balanced selection; short by {short}",
              file=sys.stderr)
    by_key = {p.key: p for p in pairs}
    seen: Counter = Counter()
    bar = tqdm(total=len(pairs), desc=f"validate {reader.split}", unit="tool", disable=not progress)

    def advance(result: BatchResult) -> None:
        p = by_key[result.key]
        seen["agree" if result.verdict.success == p.feasible_2d else "disagree"] += result.verdict.reason != ERROR
        seen["error"] += result.verdict.reason == ERROR
        bar.update(1)
        bar.set_postfix(agree=seen["agree"], disagree=seen["disagree"], error=seen["error"])

    try:
        results = run_batch([p.item() for p in pairs], run.workers, cfg, progress=advance)
    finally:
        bar.close()
    batch_s = time.perf_counter() - t0
    rows = [_row(by_key[r.key], r.verdict) for r in results]
    media = run.media or run.out
    rows = _save_cases(rows, by_key, cfg, media, run)
    meta = {
        "command": command or f"run_dataset({run})", "split_dir": str(sdir), "fingerprint": reader.manifest.get("fingerprint", ""),
        "pairs": len(pairs), "types": run.types, "workers": run.workers, "batch_wall_s": round(batch_s, 1),
        "shortfall": short, "run": asdict(run),
        "config": {"attempts": cfg.search.attempts, "retry_given_pose": cfg.search.retry_given_pose},
    }
    notes = ""
    if run.notes:
        with open(run.notes) as fh:
            notes = fh.read()
    return write_report(rows, run.out, meta, notes)


def _row(p: Pair, v: SimVerdict) -> CrossRow:
    """The report row; ``behind_sim`` [m] is how far the tool reaches behind y_b at the sim's pose."""
    from models.tools import footprint
    from sim.feasibility import place

    behind = None if v.pose is None else p.task.boundary_y - place(footprint(p.tool), v.pose).bounds[1]
    return CrossRow(p.key, p.scenario, p.feasible_2d, v, p.tool.kind, p.reason_2d,
                    {"task": p.task.to_dict(), "tool": p.tool.to_dict(),
                     "pose_2d": None if p.pose is None else p.pose.to_dict(),
                     "behind_sim": None if behind is None else round(float(behind), 4),
                     "clearance_2d": p.clearance_2d})


def _save_cases(rows: list[CrossRow], pairs: dict[str, Pair], cfg: ValidateConfig, media: str, run: DatasetRun
                ) -> list[CrossRow]:
    """Writes every disagreement's JSON (and videos, capped per category) and the example videos."""
    out, per_cat, outcomes = [], Counter(), set()
    examples = 0
    for r in rows:
        if r.sim.reason == ERROR:
            out.append(r)
            continue
        p = pairs[r.key]
        if r.feasible_2d != r.sim.success:
            folder = os.path.join(media, "disagreements", r.key)
            cat = category(r)
            video = None
            if per_cat[cat] < run.videos_per_category:
                video = _render(p, cfg, os.path.join(folder, "rollout.mp4"))
                per_cat[cat] += 1
            _write_case(folder, p, r.sim)
            out.append(_with_video(r, video, run.out))
            continue
        outcome = (r.feasible_2d, r.sim.reason)
        if examples < run.examples and outcome not in outcomes:
            outcomes.add(outcome)
            examples += 1
            video = _render(p, cfg, os.path.join(media, "examples", f"{r.key}.mp4"), frames=True)
            out.append(_with_video(r, video, run.out))
            continue
        out.append(r)
    return out


def _render(p: Pair, cfg: ValidateConfig, path: str, frames: bool = False) -> str | None:
    """The pair's video (``example_video``)."""
    item = p.item()
    return example_video(p.key, item.task, item.mesh, item.pose, cfg, path, item.footprint, frames)


def _write_case(folder: str, p: Pair, sim: SimVerdict) -> None:
    os.makedirs(folder, exist_ok=True)
    for name, obj in (("task.json", p.task.to_dict()), ("tool.json", p.tool.to_dict())):
        write_json(os.path.join(folder, name), obj)
    write_json(os.path.join(folder, "verdicts.json"), {
        "key": p.key, "type": p.scenario, "task_index": p.index, "slot": p.slot, "tool_id": p.tool_id,
        "feasible_2d": p.feasible_2d, "reason_2d": p.reason_2d,
        "pose_2d": None if p.pose is None else p.pose.to_dict(), "sim": sim.to_dict()})


def _with_video(r: CrossRow, video: str | None, out: str) -> CrossRow:
    if video is None:
        return r
    return dataclasses.replace(r, sim=dataclasses.replace(r.sim, video=os.path.relpath(video, out)))
