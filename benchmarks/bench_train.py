"""Training cost: one step of each stage at batch 16, parameter counts, checkpoint size and the
projected wall time of the full protocol (paper §4: 10,000 reconstruction steps, then 5,000
predictor steps per variant, both variants), with its validation passes.

    python benchmarks/bench_train.py --out docs/benchmarks/train.json [--device cuda]

Data are random tensors of the dataset's shapes; the meshes are the decoder's own outputs, so
the rasterizer sees stick-sized triangles as in training. Each figure is the median of
``--steps`` timed repetitions after ``--warmup``; the machine's load average is recorded
because the CPU machines are shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from learning.checkpoint import Checkpoint, code_version, save_checkpoint
from learning.config import to_dict
from learning.evaluate import evaluate
from learning.losses import multiview_iou_loss
from learning.networks import ModelConfig, ToolSynthModel, parameter_counts
from learning.train import TrainConfig, _set_mode, _trainable, train_step


def _batch(b: int, s: int, device: torch.device, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    batch = {"task_image": torch.rand(b, 3, 128, 128, generator=g), "view_rgb": torch.rand(b, 2, 3, s, s, generator=g),
             "view_sil": (torch.rand(b, 2, 1, s, s, generator=g) > 0.8).float(),
             "view_index": torch.randint(0, 13, (b, 2), generator=g), "label": torch.randint(0, 2, (b,), generator=g).float(),
             "scenario": torch.randint(0, 4, (b,), generator=g)}
    return {k: v.to(device) for k, v in batch.items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _time(fn, device: torch.device, steps: int, warmup: int) -> float:
    """Median seconds of ``fn()``."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _step_fn(model: ToolSynthModel, stage: str, cfg: TrainConfig, batch):
    opt = torch.optim.Adam(_trainable(model, stage), lr=cfg.lr)

    def fn() -> None:
        _set_mode(model, stage)
        losses = train_step(model, batch, stage, cfg)
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        opt.step()
    return fn


def bench(device: torch.device, steps: int, warmup: int, batch_size: int = 16) -> dict:
    cfg = TrainConfig(device=str(device))
    torch.manual_seed(0)
    model = ToolSynthModel(cfg.model).to(device)
    s = cfg.model.view_size
    batch = _batch(batch_size, s, device)
    out: dict = {"batch_size": batch_size, "view_size": s, "parameters": parameter_counts(model),
                 "template": {"vertices": model.decoder.n_vertices, "faces": int(model.faces.shape[0])}}
    paper = ToolSynthModel(ModelConfig.paper())
    out["parameters_paper_sized"] = parameter_counts(paper)

    with tempfile.TemporaryDirectory() as tmp:
        ck = Checkpoint(0, "task-driven", to_dict(cfg), to_dict(cfg.model), 0, "bench", code_version(), model.state_dict())
        out["checkpoint_bytes_fp16"] = save_checkpoint(Path(tmp) / "m.pt", ck, half=True).stat().st_size
        out["checkpoint_bytes_fp32"] = save_checkpoint(Path(tmp) / "f.pt", ck).stat().st_size

    step = {st: _time(_step_fn(model, st, cfg, batch), device, steps, warmup) for st in ("recon", "task-driven", "task-unaware")}
    out["seconds_per_step"] = step

    # components, forward + backward at batch 16
    rgb, sil = batch["view_rgb"][:, 0], batch["view_sil"][:, 0]
    x = torch.cat([rgb, sil], 1)
    with torch.no_grad():
        vertices = model.decoder(model.encode_tool(rgb, sil))
    comp = {}
    comp["psi"] = _time(lambda: model.tool_encoder(x).sum().backward(), device, steps, warmup)
    z = torch.randn(batch_size, cfg.model.tool_encoder.latent, device=device)
    comp["psi_prime"] = _time(lambda: model.decoder(z).sum().backward(), device, steps, warmup)
    v = vertices.clone().requires_grad_()
    comp["rasterizer_32_silhouettes"] = _time(
        lambda: multiview_iou_loss(model.silhouettes(v, batch["view_index"]), batch["view_sil"]).backward(), device,
        steps, warmup)
    comp["phi"] = _time(lambda: model.task_encoder(batch["task_image"]).sum().backward(), device, steps, warmup)
    zz = torch.randn(batch_size, 768, device=device)
    comp["sigma"] = _time(lambda: model.classifier(zz).sum().backward(), device, steps, warmup)
    xp = torch.rand(2 * batch_size, 4, s, s, device=device)
    paper_psi = paper.tool_encoder.to(device)
    comp["psi_paper_sized_both_views"] = _time(lambda: paper_psi(xp).sum().backward(), device, max(2, steps // 2), warmup)
    comp["psi_paper_sized_one_view"] = _time(lambda: paper_psi(xp[:batch_size]).sum().backward(), device,
                                             max(2, steps // 2), warmup)
    out["seconds_forward_backward"] = comp

    # validation: one item of the predictor validation (psi, psi', 2 silhouettes, phi, sigma), forward only
    vb = _batch(cfg.val_batch_size, s, device, seed=1)
    per_batch = _time(lambda: evaluate(model, [vb], device), device, max(2, steps // 3), 1)
    per_item = per_batch / cfg.val_batch_size
    out["validation_seconds_per_item"] = per_item

    n_val_recon = cfg.recon_steps // cfg.recon_val_every
    n_val_pred = cfg.predictor_steps // cfg.val_every
    n_val_items = 2500  # paper: validation split of 500 per type A-E
    recon_items = cfg.recon_val_items or n_val_items
    pred_items = cfg.val_items or n_val_items
    proj = {
        "recon_training": cfg.recon_steps * step["recon"],
        "task_driven_training": cfg.predictor_steps * step["task-driven"],
        "task_unaware_training": cfg.predictor_steps * step["task-unaware"],
        "validation": per_item * (n_val_recon * recon_items + 2 * (n_val_pred * pred_items + n_val_items) + n_val_items),
    }
    proj["total"] = sum(proj.values())
    out["projected_protocol_seconds"] = proj
    out["projected_protocol_minutes"] = proj["total"] / 60
    out["protocol"] = {"recon_steps": cfg.recon_steps, "predictor_steps": cfg.predictor_steps,
                       "recon_val_every": cfg.recon_val_every, "recon_val_items": recon_items,
                       "val_every": cfg.val_every, "val_items": pred_items, "variants": 2}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/train.json"))
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=7)
    p.add_argument("--warmup", type=int, default=2)
    args = p.parse_args()
    device = torch.device(args.device)
    load0 = os.getloadavg()
    result = {"device": str(device), "torch": torch.__version__, "threads": torch.get_num_threads(),
              "cpu_count": os.cpu_count(), "machine": platform.processor() or platform.machine(),
              "load_average_start": load0, "code_version": code_version()}
    if device.type == "cuda":
        result["gpu"] = torch.cuda.get_device_name(device)
    result.update(bench(device, args.steps, args.warmup))
    result["load_average_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
