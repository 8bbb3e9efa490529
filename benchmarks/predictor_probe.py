"""Where the predictor loses accuracy, type by type: classifiers on exact numbers and on frozen features, as JSON.

    python benchmarks/predictor_probe.py --checkpoints assets/checkpoints/task-driven.pt \
        assets/checkpoints/task-unaware.pt --phi-variants --out docs/benchmarks/predictor_probe.json
    python benchmarks/predictor_probe.py --no-exact --out docs/benchmarks/predictor_probe_phi.json

Every probe is trained on the train split (types A-D) and scored per type A-E on all of val.
"Exact" inputs are the numbers the dataset was made from: the task's target and obstacle bounds
(three slots ordered by x, each with a presence flag) and the tool's kind, handle length, width
and thickness, hook length and side. The probes:

- ``exact``: an MLP on exact task and tool numbers, what 16,000 labelled pairs allow at all;
- per checkpoint, an MLP on frozen features, exact numbers on one side: exact task + z_T (ψ of
  any of the 12 views), z_G + exact tool, z_G + z_T; next to the checkpoint's own σ on the same
  val views (the input views of ``toolsynth train``'s validation);
- ``phi_budget``: a fresh φ and σ (``learning.networks``) trained on the task image and the exact
  tool numbers, so ψ cannot be what limits it; by default with the predictor stage's budget
  (5,000 Adam steps, lr 1e-4, batch 16), the step with the lowest val A-D loss of every 500;
  plain, with mirrored batches, and after pretraining φ to regress the task's layout; with
  ``--phi-norm``, φ with a normalisation layer after every block conv; with ``--phi-coords``, φ
  given each pixel's coordinates as two more input channels (CoordConv).

The MLPs (1,024 and 512 ELU units) take 10,000 Adam steps of batch 128 at lr 1e-3 on a cosine,
16 times the samples of the predictor stage.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from learning.checkpoint import load_model, write_json
from learning.networks import Classifier, TaskEncoder, TaskEncoderConfig
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import N_VIEWS, ToolTaskDataset, task_tensor, tool_tensors
from sim.specs import SCENARIO_TYPES, TaskSpec, ToolSpec
from toolsynth.cliutil import command_line

OBSTACLE_SLOTS = 3  # E has up to three boxes; A-D at most two
Source = Callable[[Tensor, Tensor], Tensor]  # (items, views) -> (n, d) inputs


def task_numbers(task: TaskSpec) -> list[float]:
    """Target (x, y) and, per obstacle slot in order of x, (xmin, xmax, ymin, ymax, present) [m]."""
    out = list(task.target)
    boxes = sorted(task.obstacles, key=lambda b: b.cx)
    for k in range(OBSTACLE_SLOTS):
        if k < len(boxes):
            xmin, ymin, xmax, ymax = boxes[k].bounds
            out += [xmin, xmax, ymin, ymax, 1.0]
        else:
            out += [0.0] * 5
    return out


def tool_numbers(tool: ToolSpec) -> list[float]:
    """(is hook, handle length, handle width, thickness, hook length, hook side ±1 or 0)."""
    hook = float(tool.kind == "hook")
    return [hook, tool.handle_length, tool.handle_width, tool.thickness, tool.hook_length,
            hook * (1.0 if tool.hook_side == "right" else -1.0)]


class Split:
    """One pair split's exact numbers, labels and types (the first tool of every task)."""

    def __init__(self, reader: SplitReader) -> None:
        self.reader = reader
        self.tool = reader.tool_ids[:, 0].astype(np.int64)
        self.task = np.array([task_numbers(reader.task(i)) for i in range(len(reader))], np.float32)
        tools = np.array([tool_numbers(reader.tool_spec(j)) for j in range(reader.n_tools)], np.float32)
        self.tool_num = tools[self.tool]
        self.label = reader.labels[:, 0].astype(np.int64)
        self.scenario = reader.scenario

    def __len__(self) -> int:
        return len(self.label)


def standardise(train: np.ndarray, val: np.ndarray, odd: tuple[int, ...] = ()) -> tuple[Tensor, Tensor]:
    """Both arrays in units of the train split's per-column spread; columns in ``odd`` keep their zero."""
    flat = train.reshape(-1, train.shape[-1])
    mu, sd = flat.mean(0), flat.std(0) + 1e-6
    mu[list(odd)] = 0.0
    return torch.from_numpy((train - mu) / sd), torch.from_numpy((val - mu) / sd)


def per_type(pred: np.ndarray, split: Split) -> dict[str, float]:
    """Accuracy [%] per type of 0/1 predictions, and over A-D."""
    right = pred == split.label
    out = {t: round(100 * float(right[split.scenario == k].mean()), 1) for k, t in enumerate(SCENARIO_TYPES)}
    out["A-D"] = round(100 * float(right[split.scenario < 4].mean()), 2)
    return out


def items(x: Tensor) -> Source:
    return lambda i, v: x[i]


def views(per_tool: Tensor, tool: np.ndarray) -> Source:
    """z_T of item i's tool in view v, from (tools, 12, D)."""
    t = torch.from_numpy(tool)
    return lambda i, v: per_tool[t[i], v]


def mlp_probe(train: list[Source], val: list[Source], y: np.ndarray, val_views: Tensor, n_val: int,
              steps: int, seed: int = 0) -> np.ndarray:
    """0/1 val predictions of an MLP trained on the concatenated sources (random views each batch)."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    d = sum(s(torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)).shape[1] for s in train)
    net = nn.Sequential(nn.Linear(d, 1024), nn.ELU(), nn.Linear(1024, 512), nn.ELU(), nn.Linear(512, 1))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    target = torch.from_numpy(y).float()
    for _ in range(steps):
        i, v = torch.randint(len(y), (128,), generator=g), torch.randint(N_VIEWS, (128,), generator=g)
        loss = F.binary_cross_entropy_with_logits(net(torch.cat([s(i, v) for s in train], 1))[:, 0], target[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        i = torch.arange(n_val)
        return (net(torch.cat([s(i, val_views) for s in val], 1))[:, 0] > 0).numpy().astype(np.int64)


@torch.no_grad()
def encode(model, split: Split, batch: int = 256) -> tuple[Tensor, Tensor]:
    """(tools, 12, D) z_T of every library tool in every view and (items, 256) z_G."""
    r = split.reader
    zt = []
    for j in tqdm(range(r.n_tools), desc=f"ψ {r.split}", leave=False, disable=None):
        rgb, sil = r.tool_views(j, list(range(N_VIEWS)))
        zt.append(model.encode_tool(*tool_tensors(rgb, sil, model.cfg.view_size)))
    zg = [model.encode_task(task_tensor(np.stack([r.task_image(i) for i in range(s, min(len(r), s + batch))])))
          for s in range(0, len(r), batch)]
    return torch.stack(zt), torch.cat(zg)


PHI_VARIANTS = ("plain", "mirror", "layout")


def phi_budget(train: Split, val: Split, images: np.ndarray, val_images: np.ndarray, variant: str = "plain",
               steps: int = 5000, lr: float = 1e-4, batch: int = 16, every: int = 500, pretrain: int = 2500,
               seed: int = 0, norm: str = "none", coords: bool = False) -> dict:
    """A fresh φ and σ on (task image, exact tool numbers) with the predictor stage's budget.

    ``variant``: ``plain``; ``mirror``, half of every batch flipped left to right (task image and
    hook side: the workspace, the task camera and every sampler are symmetric about x = 0); or
    ``layout``, φ first trained for ``pretrain`` steps to regress the exact task numbers (a linear
    head on z_G, mean squared error in train-spread units), then as ``plain``.
    """
    if variant not in PHI_VARIANTS:
        raise ValueError(f"unknown φ variant {variant!r}; valid: {list(PHI_VARIANTS)}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    tools, val_tools = standardise(train.tool_num, val.tool_num, odd=(5,))
    phi, sigma = TaskEncoder(TaskEncoderConfig(norm=norm, coords=coords)), Classifier(256 + tools.shape[1])
    opt = torch.optim.Adam([*phi.parameters(), *sigma.parameters()], lr)
    labels = torch.from_numpy(train.label)
    out: dict = {"variant": variant}
    if variant == "layout":
        layout = standardise(train.task, val.task)[0]
        head = nn.Linear(256, layout.shape[1])
        pre = torch.optim.Adam([*phi.parameters(), *head.parameters()], lr)
        for _ in tqdm(range(pretrain), desc="φ layout", leave=False, disable=None):
            i = rng.integers(len(train), size=batch)
            loss = F.mse_loss(head(phi(task_tensor(images[i]))), layout[i])
            pre.zero_grad()
            loss.backward()
            pre.step()
        out |= {"pretrain_steps": pretrain, "layout_mse": round(float(loss.detach()), 4)}

    def logits(img: np.ndarray, tool: Tensor) -> Tensor:
        return sigma(torch.cat([phi(task_tensor(img)), tool], 1))

    best: dict = {"val_loss_A-D": float("inf")}
    for step in tqdm(range(1, steps + 1), desc=f"φ {variant}", leave=False, disable=None):
        i = rng.integers(len(train), size=batch)
        img, tool = images[i], tools[i]
        if variant == "mirror":
            flip = rng.random(batch) < 0.5
            img, tool = img.copy(), tool.clone()
            img[flip] = img[flip][:, :, ::-1]
            tool[torch.from_numpy(flip), 5] *= -1
        loss = F.cross_entropy(logits(img, tool), labels[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % every == 0:
            phi.eval()
            sigma.eval()
            with torch.no_grad():
                z = torch.cat([logits(val_images[s:s + 250], val_tools[s:s + 250]) for s in range(0, len(val), 250)])
            phi.train()
            sigma.train()
            ce = F.cross_entropy(z, torch.from_numpy(val.label), reduction="none").numpy()
            vl = float(ce[val.scenario < 4].mean())
            if vl < best["val_loss_A-D"]:
                best = {"val_loss_A-D": round(vl, 4), "step": step, "acc": per_type(z.argmax(1).numpy(), val)}
    return out | best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoints", type=Path, nargs="*", default=[], help="checkpoints whose ψ and φ to probe")
    p.add_argument("--data", type=Path, default=Path("data"), help="dataset root (train and val splits)")
    p.add_argument("--steps", type=int, default=10_000, help="MLP probe steps (batch 128)")
    p.add_argument("--phi-variants", nargs="*", default=list(PHI_VARIANTS), choices=PHI_VARIANTS,
                   help="fresh-φ probes to run (about 10 CPU-min each; none: skip)")
    p.add_argument("--phi-steps", type=int, default=5000, help="fresh-φ steps (the predictor stage's 5,000)")
    p.add_argument("--phi-lr", type=float, default=1e-4, help="fresh-φ Adam rate (appendix B: 1e-4)")
    p.add_argument("--phi-batch", type=int, default=16, help="fresh-φ batch (appendix B: 16)")
    p.add_argument("--phi-norm", default="none", choices=TaskEncoderConfig.NORMS,
                   help="fresh-φ normalisation after every block conv (appendix B: none)")
    p.add_argument("--phi-coords", action="store_true",
                   help="fresh φ with each pixel's x and y as two more input channels (CoordConv)")
    p.add_argument("--no-exact", action="store_true", help="skip the probe on exact numbers alone")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    train, val = Split(SplitReader(a.data / "train")), Split(SplitReader(a.data / "val"))
    ds = ToolTaskDataset(val.reader)  # validation's input view of every val item
    val_views = torch.tensor([int(ds[i]["view_index"][0]) for i in range(len(val))])
    task_t, task_v = standardise(train.task, val.task)
    tool_t, tool_v = standardise(train.tool_num, val.tool_num, odd=(5,))
    out: dict = {"command": command_line(),
                 "machine": platform.processor() or platform.machine(), "threads": a.threads,
                 "torch": torch.__version__, "n_train": len(train), "n_val": len(val), "mlp_steps": a.steps}

    def fit(tr: list[Source], va: list[Source]) -> dict[str, float]:
        return per_type(mlp_probe(tr, va, train.label, val_views, len(val), a.steps), val)

    if not a.no_exact:
        out["exact"] = fit([items(task_t), items(tool_t)], [items(task_v), items(tool_v)])
        print("exact task + exact tool", out["exact"], flush=True)
    out["checkpoints"] = {}
    for path in a.checkpoints:
        model, _ = load_model(path)
        (zt_t, zg_t), (zt_v, zg_v) = encode(model, train), encode(model, val)
        with torch.no_grad():
            own = (model.success_probability(zg_v, zt_v[torch.from_numpy(val.tool), val_views]) > 0.5).numpy()
        (zt_t, zt_v), (zg_t, zg_v) = standardise(zt_t.numpy(), zt_v.numpy()), standardise(zg_t.numpy(), zg_v.numpy())
        zt_tr, zt_va = views(zt_t, train.tool), views(zt_v, val.tool)
        row = {"own_sigma": per_type(own.astype(np.int64), val),
               "exact_task+z_T": fit([items(task_t), zt_tr], [items(task_v), zt_va]),
               "z_G+exact_tool": fit([items(zg_t), items(tool_t)], [items(zg_v), items(tool_v)]),
               "z_G+z_T": fit([items(zg_t), zt_tr], [items(zg_v), zt_va])}
        out["checkpoints"][str(path)] = row
        print(path, json.dumps(row), flush=True)
    if a.phi_variants:
        images = np.stack([train.reader.task_image(i) for i in range(len(train))])
        val_images = np.stack([val.reader.task_image(i) for i in range(len(val))])
        out["phi_budget"] = []
        for variant in a.phi_variants:
            out["phi_budget"].append(phi_budget(train, val, images, val_images, variant, a.phi_steps, a.phi_lr,
                                                a.phi_batch, norm=a.phi_norm, coords=a.phi_coords)
                                      | {"steps": a.phi_steps, "lr": a.phi_lr, "batch": a.phi_batch, "norm": a.phi_norm,
                                         "coords": a.phi_coords})
            print("fresh φ, exact tool, predictor budget", out["phi_budget"][-1], flush=True)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.out, out)


if __name__ == "__main__":
    main()
