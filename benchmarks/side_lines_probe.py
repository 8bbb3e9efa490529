"""How many feasible labels rest on a pose that passes outside the workspace's side lines? As JSON.

    python benchmarks/side_lines_probe.py --data data --out docs/benchmarks/side_lines.json

The 2D check (``sim.feasibility``, the paper's appendix A) constrains a pose only by the front
boundary and the obstacles. The B band and the D wall end at a side line (x = ±0.45 m,
``models.world.WORKSPACE_HALF_WIDTH``), so a long enough hook may reach round the end of the
band outside the red lines, where the task image shows 5 cm of empty table. Here every
obstacle that reaches a side line is extended far past it and the feasible pairs are judged
again: those that turn infeasible are feasible only outside the workspace.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

from learning.checkpoint import write_json
from models.tools import footprint
from models.world import WORKSPACE_HALF_WIDTH as XW
from sim.dataset.reader import SplitReader
from sim.feasibility import check
from sim.specs import SCENARIO_TYPES, Box, TaskSpec, ToolSpec
from toolsynth.cliutil import command_line

FAR = 3.0  # [m] where an obstacle that reaches a side line is made to end


def closed_sides(task: TaskSpec) -> TaskSpec:
    """``task`` with every obstacle that reaches a side line extended to ±``FAR``."""
    boxes = []
    for b in task.obstacles:
        x0, y0, x1, y1 = b.bounds
        boxes.append(Box.from_bounds(-FAR if x0 <= -XW + 1e-6 else x0, y0, FAR if x1 >= XW - 1e-6 else x1, y1,
                                     b.height))
    return dataclasses.replace(task, obstacles=tuple(boxes))


def split_pairs(reader: SplitReader) -> Iterator[tuple[TaskSpec, ToolSpec, bool]]:
    """Every (task, tool, label) pair of a split, task by task."""
    for i in range(len(reader)):
        task = reader.task(i)
        for j, label in zip(reader.tool_ids[i], reader.labels[i]):
            if j >= 0:
                yield task, reader.tool_spec(int(j)), bool(label)


def probe(reader: SplitReader) -> dict[str, dict[str, int | float]]:
    counts: Counter = Counter()
    for task, tool, label in split_pairs(reader):
        if label:
            counts[task.scenario, "feasible"] += 1
            if not check(closed_sides(task), footprint(tool)).feasible:
                counts[task.scenario, "only_outside"] += 1
    out = {}
    for t in SCENARIO_TYPES:
        n, k = counts[t, "feasible"], counts[t, "only_outside"]
        if n:
            out[t] = {"feasible_pairs": n, "feasible_only_outside": k, "share": round(k / n, 4)}
    return out


def probe_splits(probe: Callable[[SplitReader], dict], description: str, splits: list[str], out: Path,
                 **extra: object) -> int:
    """The command line of a probe of a dataset's pairs (``--data``, ``--splits``, ``--out``): runs
    ``probe`` on each split and writes its results, with ``extra`` and the command, as JSON."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--data", type=Path, default=Path("data"))
    p.add_argument("--splits", nargs="+", default=splits)
    p.add_argument("--out", type=Path, default=out)
    args = p.parse_args()
    t0 = time.perf_counter()
    result = {"command": command_line(), **extra,
              "splits": {s: probe(SplitReader(args.data / s)) for s in args.splits}}
    result["seconds"] = round(time.perf_counter() - t0, 1)
    write_json(args.out, result)
    print(result)
    return 0


if __name__ == "__main__":
    sys.exit(probe_splits(probe, __doc__.split("\n\n")[0], ["train", "val"], Path("docs/benchmarks/side_lines.json"),
                          far_m=FAR))
