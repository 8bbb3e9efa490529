"""Held-out silhouette IoU of a checkpoint at the view size it was trained on and at the dataset's
own 128 px, as JSON.

    python benchmarks/iou_resolution.py --checkpoint assets/checkpoints/task-driven.pt --data data/val \
        --out docs/benchmarks/iou_resolution.json

The training metric (``learning.evaluate``) compares the decoded mesh's sharp silhouette with the
ground truth average-pooled to the encoder's 64 px and thresholded at 0.5. A 2 cm handle is
1.7 px wide there, so a one-pixel boundary error costs a thin tool much of its IoU. Here the same
mesh, decoded from the same 64 px input view, is also rendered at 128 px and compared with the
stored 128 px silhouette: the difference between the two numbers is what the coarse grid costs.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import torch
from torch import Tensor
from torch.utils.data import DataLoader, Subset

from learning.checkpoint import load_model
from learning.data import item_groups, stratified
from learning.evaluate import EVAL_SIGMA, hard_iou
from models.cameras import IMAGE_SIZE
from sim.dataset.reader import SplitReader
from sim.dataset.store import write_json
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES


@torch.no_grad()
def measure(checkpoint: Path, split: Path, n: int, seed: int = 0, batch_size: int = 64) -> dict:
    model, ck = load_model(checkpoint)
    reader = SplitReader(split)
    size = model.cfg.view_size
    small = ToolTaskDataset(reader, tool_size=size, seed=seed)
    full = ToolTaskDataset(reader, tool_size=IMAGE_SIZE, seed=seed)  # same seed: the same two views per item
    keep = stratified(item_groups(small), n)
    iou: dict[int, list[Tensor]] = {size: [], IMAGE_SIZE: []}
    types: list[Tensor] = []
    for b_small, b_full in zip(DataLoader(Subset(small, keep), batch_size=batch_size),
                               DataLoader(Subset(full, keep), batch_size=batch_size)):
        vertices, _ = model.decode(model.encode_tool(b_small["view_rgb"][:, 0], b_small["view_sil"][:, 0]))
        held_out = b_small["view_index"][:, 1:]
        for px, b in ((size, b_small), (IMAGE_SIZE, b_full)):
            pred = model.silhouettes(vertices, held_out, size=px, sigma=EVAL_SIGMA)[:, 0]
            iou[px].append(hard_iou(pred, b["view_sil"][:, 1, 0]))
        types.append(b_small["scenario"])
    t = torch.cat(types)
    out = {"checkpoint": str(checkpoint), "step": ck.step, "split": str(split), "items": len(t),
           "view_size": size, "eval_sigma_px2": EVAL_SIGMA}
    for px, values in iou.items():
        v = torch.cat(values)
        out[f"iou_heldout_{px}px"] = float(v.mean())
        out[f"iou_heldout_{px}px_by_type"] = {name: float(v[t == i].mean()) for i, name in enumerate(SCENARIO_TYPES)
                                              if (t == i).any()}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--n", type=int, default=0, help="items, stratified by type and label (0 = all)")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/iou_resolution.json"))
    args = p.parse_args()
    result = {"threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
              "runs": [measure(c, args.data, args.n) for c in args.checkpoint]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
