"""Does σ check that B's target lies behind the gap? A probe of what σ learned, as JSON.

    python benchmarks/gap_alignment_probe.py --checkpoint assets/checkpoints/task-driven.pt \
        assets/checkpoints/task-unaware.pt --data data/val --out docs/results/gap_alignment.json

B's sampler (``sim.scenarios.sample_b``) puts the target within a quarter of the gap's width of
the gap's centre, so in training a thin enough stick always works and where the target sits
along the band never matters. E's walls with narrow passages look like such a band, but the
target is behind the solid part. This takes feasible (task, tool) items of type B, moves each
target sideways by 8-15 cm behind the solid band (same depth), judges the same tool on the moved
task with the 2D check, renders the moved task image and asks σ. If σ has learned the gap's
relation to the target it should reject the moved tasks the 2D check rejects.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Subset

from learning.checkpoint import load_model
from learning.data import item_labels
from learning.experiments import encode_instances
from models.tools import footprint
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import ToolTaskDataset
from sim.feasibility import check
from sim.render import TaskRenderer
from sim.specs import TaskSpec

SHIFT = (0.08, 0.15)  # [m] sideways move of the target, either direction
X_LIMIT = 0.4  # [m] keep the moved target inside the workspace (half width 0.45)


def moved_tasks(reader: SplitReader, items: list[int], seed: int) -> list[TaskSpec]:
    rng = np.random.default_rng(seed)
    out = []
    for i in items:
        t = reader.task(i)
        off = rng.uniform(*SHIFT) * (1 if rng.random() < 0.5 else -1)
        x = float(np.clip(t.target[0] + off, -X_LIMIT, X_LIMIT))
        out.append(TaskSpec(t.scenario, (round(x, 4), t.target[1]), t.obstacles, t.boundary_y, t.target_radius))
    return out


@torch.no_grad()
def probe(checkpoint: Path, reader: SplitReader, items: list[int], truth: np.ndarray, images: torch.Tensor) -> dict:
    model, ck = load_model(checkpoint)
    z_tool, z_task = encode_instances(model, Subset(ToolTaskDataset(reader, seed=0), items), "cpu")
    p_orig = model.success_probability(z_task, z_tool).numpy()
    p_moved = model.success_probability(model.encode_task(images), z_tool).numpy()
    out = {"checkpoint": str(checkpoint), "step": ck.step,
           "original_called_feasible": float((p_orig > 0.5).mean()), "original_mean_p": float(p_orig.mean()),
           "moved_mean_p": float(p_moved.mean())}
    for name, mask in (("moved_2d_infeasible", ~truth), ("moved_2d_feasible", truth)):
        if mask.any():
            out[f"{name}_called_feasible"] = float((p_moved[mask] > 0.5).mean())
    out["moved_accuracy"] = float(((p_moved > 0.5) == truth).mean())
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--n", type=int, default=200, help="feasible B items to move (the split's first)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/results/gap_alignment.json"))
    args = p.parse_args()
    reader = SplitReader(args.data)
    labels = item_labels(reader)
    items = [i for i in range(len(reader)) if reader.task(i).scenario == "B" and labels[i] == 1][:args.n]
    tasks = moved_tasks(reader, items, args.seed)
    truth = np.array([check(t, footprint(reader.tool_spec(int(reader.tool_ids[i][0])))).feasible
                      for t, i in zip(tasks, items)])
    renderer = TaskRenderer()
    images = torch.from_numpy(np.stack([renderer.render(t) for t in tasks])).permute(0, 3, 1, 2).float() / 255
    renderer.close()
    result = {"split": str(args.data), "items": len(items), "shift_m": SHIFT, "seed": args.seed,
              "moved_2d_feasible_share": float(truth.mean()),
              "runs": [probe(c, reader, items, truth, images) for c in args.checkpoint]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
