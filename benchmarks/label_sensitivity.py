"""How much of a split's labels turns on geometry finer than the model's pixels, as JSON.

    python benchmarks/label_sensitivity.py --data data/val --checkpoint assets/checkpoints/*.pt \
        --out docs/benchmarks/label_sensitivity.json

φ sees the task at 128 px (``models.cameras.TASK_VIEW_EXTENT`` / 128 = 7.8 mm per pixel) and ψ
the tool at 64 px (``TOOL_VIEW_EXTENT`` / 64 = 11.7 mm per pixel), while B's gaps are 3-9 cm
wide and handles 1.5-7 cm. For every item the 2D check judges ``--draws`` copies of its (task,
tool) pair moved by less than half a pixel: every obstacle edge and the target by up to half a
task pixel, the tool's handle length, handle width and hook length by up to half a tool pixel
(uniform, independent). An item is *resolution-sensitive* when some copy's verdict differs from
its label. Grey levels of the average-pooled images carry some sub-pixel information, so this
is no hard bound on accuracy; it says how many labels a model can only get right by resolving
edges to better than a pixel, and, with ``--checkpoint``, how each σ's errors split between those
items and the rest.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from learning.data import item_labels
from models.cameras import IMAGE_SIZE, TASK_VIEW_EXTENT, TOOL_VIEW_EXTENT
from models.tools import footprint
from sim.dataset.reader import SplitReader
from sim.dataset.store import write_json
from sim.feasibility import check
from sim.specs import SCENARIO_TYPES, Box, TaskSpec, ToolSpec

TASK_HALF_PIXEL = TASK_VIEW_EXTENT / IMAGE_SIZE / 2  # [m] φ's input is the full 128 px task image
MIN_SIZE = 0.005  # [m] a jittered tool dimension is kept at least this large


def jitter_task(t: TaskSpec, h: float, rng: np.random.Generator) -> TaskSpec:
    boxes = []
    for b in t.obstacles:
        x0, y0, x1, y1 = np.asarray(b.bounds) + rng.uniform(-h, h, 4)
        boxes.append(Box.from_bounds(x0, y0, x1, y1, b.height))
    x, y = np.asarray(t.target) + rng.uniform(-h, h, 2)
    return replace(t, target=(float(x), float(max(y, t.boundary_y + 1e-3))), obstacles=tuple(boxes))


def jitter_tool(s: ToolSpec, h: float, rng: np.random.Generator) -> ToolSpec:
    length, width, hook = np.maximum(np.array([s.handle_length, s.handle_width, s.hook_length])
                                     + rng.uniform(-h, h, 3), MIN_SIZE)
    if s.kind == "stick":
        return replace(s, handle_length=float(length), handle_width=float(width))
    return replace(s, handle_length=float(max(length, width + MIN_SIZE)), handle_width=float(width),
                   hook_length=float(hook))


def flips(reader: SplitReader, items: np.ndarray, labels: np.ndarray, draws: int, tool_half_pixel: float,
          seed: int) -> np.ndarray:
    """(items,) number of the ``draws`` jittered copies whose verdict differs from the item's label."""
    out = np.zeros(len(items), dtype=int)
    for k, (i, label) in enumerate(zip(tqdm(items, desc="jittered checks", unit="item"), labels)):
        rng = np.random.default_rng([seed, int(i)])
        task, tool = reader.task(int(i)), reader.tool_spec(int(reader.tool_ids[i][0]))
        out[k] = sum(check(jitter_task(task, TASK_HALF_PIXEL, rng),
                           footprint(jitter_tool(tool, tool_half_pixel, rng))).feasible != label
                     for _ in range(draws))
    return out


@torch.no_grad()
def predictions(checkpoint: Path, split: Path, items: np.ndarray) -> tuple[np.ndarray, int]:
    """(σ's verdict on each item, with training's validation views; the tool view size)."""
    from torch.utils.data import Subset

    from learning.checkpoint import load_model
    from learning.latent import encode_instances
    from sim.dataset.torch_data import ToolTaskDataset

    model, _ = load_model(checkpoint)
    data = ToolTaskDataset(split, tool_size=model.cfg.view_size, seed=0)
    z_tool, z_task = encode_instances(model, Subset(data, [int(i) for i in items]), "cpu")
    return (model.success_probability(z_task, z_tool) > 0.5).numpy(), model.cfg.view_size


def sensitivity(scenario: np.ndarray, labels: np.ndarray, n_flips: np.ndarray) -> dict:
    """Per type: items, and the share of them (all, feasible, infeasible) that is resolution-sensitive."""
    out = {}
    for s, name in enumerate(SCENARIO_TYPES):
        m = scenario == s
        sens, y = n_flips[m] > 0, labels[m]
        if m.any():
            out[name] = {"items": int(m.sum()), "sensitive_share": float(sens.mean()),
                         "sensitive_share_feasible": float(sens[y].mean()) if y.any() else None,
                         "sensitive_share_infeasible": float(sens[~y].mean()) if (~y).any() else None}
    return out


def errors(scenario: np.ndarray, labels: np.ndarray, n_flips: np.ndarray, pred: np.ndarray) -> dict:
    """Per type: σ's accuracy on all, the resolution-sensitive and the other items, and its errors."""
    out = {}
    for s, name in enumerate(SCENARIO_TYPES):
        m = scenario == s
        sens, wrong = n_flips[m] > 0, pred[m] != labels[m]
        if m.any():
            out[name] = {"acc": float(1 - wrong.mean()),
                         "acc_sensitive": float(1 - wrong[sens].mean()) if sens.any() else None,
                         "acc_insensitive": float(1 - wrong[~sens].mean()) if (~sens).any() else None,
                         "errors": int(wrong.sum()), "errors_on_sensitive": int((wrong & sens).sum())}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--checkpoint", type=Path, nargs="*", default=[], help="also split these σ's errors")
    p.add_argument("--draws", type=int, default=8, help="jittered copies judged per item")
    p.add_argument("--per-type", type=int, default=500, help="items per type (the split's first)")
    p.add_argument("--tool-pixels", type=int, default=64, help="tool view size the model sees (ψ's input)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/label_sensitivity.json"))
    args = p.parse_args()
    if args.draws < 1 or args.per_type < 1:
        p.error(f"--draws and --per-type must be >= 1, got {args.draws}, {args.per_type}")
    reader = SplitReader(args.data)
    scenario = np.asarray(reader.scenario)
    items = np.concatenate([np.nonzero(scenario == s)[0][:args.per_type] for s in range(len(SCENARIO_TYPES))])
    labels = item_labels(reader)[items].astype(bool)
    preds = [predictions(c, args.data, items) for c in args.checkpoint]
    tool_pixels = {size for _, size in preds} or {args.tool_pixels}
    if len(tool_pixels) > 1:
        p.error(f"the checkpoints see tools at different sizes {sorted(tool_pixels)}; give one size at a time")
    tool_half_pixel = TOOL_VIEW_EXTENT / tool_pixels.pop() / 2
    n_flips = flips(reader, items, labels, args.draws, tool_half_pixel, args.seed)
    result = {"split": str(args.data), "draws": args.draws, "seed": args.seed, "task_half_pixel_m": TASK_HALF_PIXEL,
              "tool_half_pixel_m": tool_half_pixel, "cpu_count": os.cpu_count(),
              "by_type": sensitivity(scenario[items], labels, n_flips),
              "runs": [{"checkpoint": str(c), "by_type": errors(scenario[items], labels, n_flips, pred)}
                       for c, (pred, _) in zip(args.checkpoint, preds)]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
