"""The model card's validation row of checkpoints, as JSON: ``learning.evaluate`` (the metrics
``toolsynth train`` selects on) over every item of a split.

    python benchmarks/val_metrics.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        --data data/val --out docs/benchmarks/val_metrics.json

Per checkpoint: the task loss and accuracy over types A-D (the selection criterion), the
accuracy per type A-E, and the held-out silhouette IoU, with the same input views (``--seed``)
as training's validation.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from learning.checkpoint import load_model
from learning.evaluate import evaluate
from sim.dataset.store import write_json
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES


@torch.no_grad()
def measure(checkpoint: Path, split: Path, seed: int = 0, batch_size: int = 64) -> dict:
    model, ck = load_model(checkpoint)
    data = ToolTaskDataset(split, tool_size=model.cfg.view_size, seed=seed)
    metrics, _ = evaluate(model, DataLoader(data, batch_size=batch_size), torch.device("cpu"), n_images=0)
    return {"checkpoint": str(checkpoint), "stage": ck.stage, "step": ck.step, "split": str(split),
            "items": len(data), "task_loss_A_D": metrics["task_loss"], "acc_A_D": metrics["acc"],
            "acc_by_type": {t: metrics[f"acc_{t}"] for t in SCENARIO_TYPES if f"acc_{t}" in metrics},
            "iou_heldout": metrics["iou_heldout"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--seed", type=int, default=0, help="input views, as toolsynth train's --seed")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/val_metrics.json"))
    args = p.parse_args()
    result = {"threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
              "runs": [measure(c, args.data, args.seed) for c in args.checkpoint]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
