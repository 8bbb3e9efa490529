"""How true to size ψ' decodes real tools: the top-down footprint of decoded val tools against the tool's own.

    python benchmarks/decoder_footprint.py --checkpoint assets/checkpoints/task-driven.pt runs/refine-td/model.pt \
        --data data/val --out docs/benchmarks/decoder_footprint.json

For stratified val items, each tool is encoded from its input view, decoded, and its top-down
polygon taken as the 2D check takes it (``learning.judge.topdown_polygon``); the true polygon is
``models.tools.footprint`` of the tool's spec. Reported per checkpoint: medians of the area, x-extent
(across the handle) and y-extent (along it) ratios, decoded over true, and the mean polygon IoU.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Subset

from learning.checkpoint import load_model
from learning.data import item_groups, stratified
from learning.judge import topdown_polygon
from learning.latent import decode, encode_instances
from models.tools import footprint
from sim.dataset.store import write_json
from sim.dataset.torch_data import ToolTaskDataset


def _dims(poly) -> tuple[float, float, float]:
    if poly is None or poly.is_empty:
        return 0.0, 0.0, 0.0
    x0, y0, x1, y1 = poly.bounds
    return poly.area, x1 - x0, y1 - y0


def measure(checkpoint: Path, val: ToolTaskDataset, picks: list[int]) -> dict:
    model, ck = load_model(checkpoint)
    true = [footprint(val.reader.tool_spec(int(val.reader.tool_ids[i][0]))) for i in picks]
    z, _ = encode_instances(model, Subset(val, picks), torch.device("cpu"), tasks=False)
    faces, template = model.faces.numpy(), model.decoder.template_vertices.numpy()
    decoded = [topdown_polygon(v, faces, template_vertices=template) for v in decode(model, z)]
    ratio = np.array([_dims(p) for p in decoded]) / np.array([_dims(t) for t in true])
    iou = [p.intersection(t).area / p.union(t).area if p is not None and not p.is_empty else 0.0
           for p, t in zip(decoded, true)]
    return {"checkpoint": str(checkpoint), "decoder_refine": ck.config.get("decoder_refine"), "items": len(picks),
            "area_ratio_median": float(np.median(ratio[:, 0])), "x_extent_ratio_median": float(np.median(ratio[:, 1])),
            "y_extent_ratio_median": float(np.median(ratio[:, 2])), "footprint_iou_mean": float(np.mean(iou))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, default=Path("data/val"), help="a split with tool specs (default: data/val)")
    p.add_argument("--items", type=int, default=500, help="stratified items (default: 500)")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/decoder_footprint.json"))
    args = p.parse_args()
    val = ToolTaskDataset(args.data)
    picks = stratified(item_groups(val), args.items)
    runs = []
    for ck in args.checkpoint:
        runs.append(measure(ck, val, picks))
        print(json.dumps(runs[-1]))
    result = {"split": str(args.data), "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(), "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)


if __name__ == "__main__":
    main()
