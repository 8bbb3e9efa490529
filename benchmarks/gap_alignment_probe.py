"""Does σ check that B's target lies behind the gap? A probe of what σ learned, as JSON.

    python benchmarks/gap_alignment_probe.py --checkpoint assets/checkpoints/task-driven.pt \
        assets/checkpoints/task-unaware.pt --data data/val --out docs/results/gap_alignment.json

The first version of B's sampler put the target within a quarter of the gap's width of the
gap's centre, so in training a thin enough stick always worked and where the target sat along
the band never mattered; E's walls with narrow passages look like such a band, but the target
is behind the solid part (``sim.scenarios.B_TARGET_SPREAD`` now spreads B's targets along the
band). The probe takes val B items in order, puts each target right behind the gap's centre
(same depth) and keeps the first ``--n`` whose tool the 2D check accepts there ("centred").
It then moves each target 8-15 cm sideways, behind the solid band ("moved"), judges the same
tool again, renders both task images and asks σ. If σ has learned the gap's relation to the
target it accepts the centred tasks and rejects the moved ones the 2D check rejects. The
probe tasks depend only on the split's obstacles and tools, so checkpoints trained on data of
either sampler version can be compared on the same tasks.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Subset

from learning.checkpoint import load_model
from learning.latent import encode_instances
from models.tools import footprint
from sim.dataset.reader import SplitReader
from sim.dataset.store import write_json
from sim.dataset.torch_data import ToolTaskDataset
from sim.feasibility import check
from sim.render import TaskRenderer
from sim.specs import TaskSpec

SHIFT = (0.08, 0.15)  # [m] sideways move of the target, either direction
X_LIMIT = 0.4  # [m] keep the moved target inside the workspace (half width 0.45)


def _with_target(t: TaskSpec, x: float) -> TaskSpec:
    return replace(t, target=(round(x, 4), t.target[1]))


def gap_centre(t: TaskSpec) -> float:
    left, right = sorted(t.obstacles, key=lambda b: b.bounds[0])
    return (left.bounds[2] + right.bounds[0]) / 2


def probe_tasks(reader: SplitReader, n: int, seed: int) -> tuple[list[int], list[TaskSpec], list[TaskSpec], np.ndarray]:
    """(items, centred tasks, moved tasks, 2D verdict of each item's tool on its moved task)."""
    rng = np.random.default_rng(seed)
    items, centred, moved, truth = [], [], [], []
    for i in range(len(reader)):
        t = reader.task(i)
        if t.scenario != "B":
            continue
        tool = footprint(reader.tool_spec(int(reader.tool_ids[i][0])))
        c = _with_target(t, gap_centre(t))
        if not check(c, tool).feasible:
            continue
        off = rng.uniform(*SHIFT) * (1 if rng.random() < 0.5 else -1)
        m = _with_target(c, float(np.clip(c.target[0] + off, -X_LIMIT, X_LIMIT)))
        items.append(i)
        centred.append(c)
        moved.append(m)
        truth.append(check(m, tool).feasible)
        if len(items) == n:
            break
    return items, centred, moved, np.array(truth)


@torch.no_grad()
def probe(checkpoint: Path, reader: SplitReader, items: list[int], truth: np.ndarray,
          centred: torch.Tensor, moved: torch.Tensor) -> dict:
    model, ck = load_model(checkpoint)
    z_tool, _ = encode_instances(model, Subset(ToolTaskDataset(reader, seed=0), items), "cpu", tasks=False)
    p_centred = model.success_probability(model.encode_task(centred), z_tool).numpy()
    p_moved = model.success_probability(model.encode_task(moved), z_tool).numpy()
    out = {"checkpoint": str(checkpoint), "step": ck.step, "data_fingerprint": ck.data_fingerprint,
           "centred_called_feasible": float((p_centred > 0.5).mean()), "centred_mean_p": float(p_centred.mean()),
           "moved_mean_p": float(p_moved.mean())}
    for name, mask in (("moved_2d_infeasible", ~truth), ("moved_2d_feasible", truth)):
        if mask.any():
            out[f"{name}_called_feasible"] = float((p_moved[mask] > 0.5).mean())
    out["moved_accuracy"] = float(((p_moved > 0.5) == truth).mean())
    return out


def _images(renderer: TaskRenderer, tasks: list[TaskSpec]) -> torch.Tensor:
    return torch.from_numpy(np.stack([renderer.render(t) for t in tasks])).permute(0, 3, 1, 2).float() / 255


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--n", type=int, default=200, help="B items to probe (the split's first that qualify)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/results/gap_alignment.json"))
    args = p.parse_args()
    reader = SplitReader(args.data)
    items, centred, moved, truth = probe_tasks(reader, args.n, args.seed)
    renderer = TaskRenderer()
    images = _images(renderer, centred), _images(renderer, moved)
    renderer.close()
    result = {"split": str(args.data), "items": len(items), "shift_m": SHIFT, "seed": args.seed,
              "moved_2d_feasible_share": float(truth.mean()),
              "runs": [probe(c, reader, items, truth, *images) for c in args.checkpoint]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
