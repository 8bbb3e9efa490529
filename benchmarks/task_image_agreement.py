"""How well a task read back from its image (``sim.task_image``) stands in for its spec, as JSON.

    python benchmarks/task_image_agreement.py --data data/val --out docs/benchmarks/task_image_agreement.json

For every (task, tool) item of the split, the 2D check judges the tool on the task's spec and on
the spec read off the task image: the dataset's stored 128 px image and, for comparison, the
spec rendered again at 512 px. Reported per type: how often the two verdicts agree, whether
the layout's type is read right, and the largest and mean error of the recovered box edges,
target and boundary [mm].
"""

from __future__ import annotations

import argparse
import platform
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from learning.checkpoint import write_json
from models.tools import footprint
from sim.dataset.reader import SplitReader
from sim.feasibility import check
from sim.render import TaskRenderer
from sim.task_image import geometry_error, task_from_image

SIZES = (128, 512)


def measure(split: Path) -> dict:
    reader = SplitReader(split)
    renderer = TaskRenderer(SIZES[1])
    rows: dict[int, dict[str, list]] = {s: defaultdict(list) for s in SIZES}
    try:
        for i in tqdm(range(len(reader)), desc="tasks", unit="task"):
            task = reader.task(i)
            tool = footprint(reader.tool_spec(int(reader.tool_ids[i][0])))
            truth = check(task, tool).feasible
            for size, image in ((SIZES[0], reader.task_image(i)), (SIZES[1], renderer.render(task))):
                parsed = task_from_image(image)
                agree, typed = check(parsed, tool).feasible == truth, parsed.scenario == task.scenario
                rows[size][task.scenario].append((agree, typed, geometry_error(task, parsed)))
    finally:
        renderer.close()
    out = {}
    for size, by_type in rows.items():
        summary = {}
        for scenario in sorted(by_type):
            agree, typed, err = (np.array(c, dtype=float) for c in zip(*by_type[scenario]))
            summary[scenario] = {"n": len(agree), "verdict_agreement": float(agree.mean()),
                                 "type_right": float(typed.mean()), "max_error_mm": float(err.max() * 1000),
                                 "mean_error_mm": float(err.mean() * 1000)}
        every = [r for s in by_type.values() for r in s]
        summary["total"] = {"n": len(every), "verdict_agreement": float(np.mean([r[0] for r in every])),
                            "type_right": float(np.mean([r[1] for r in every]))}
        out[f"{size}px"] = summary
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/task_image_agreement.json"))
    args = p.parse_args()
    t0 = time.perf_counter()
    result = {"split": str(args.data), "machine": platform.processor() or platform.machine(), **measure(args.data)}
    result["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print({k: v["total"] for k, v in result.items() if k.endswith("px")})


if __name__ == "__main__":
    main()
