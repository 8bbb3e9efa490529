"""Training cost: one step of each stage at batch 16, parameter counts, checkpoint size and the
projected wall time of the full protocol (paper §4: 10,000 reconstruction steps, then 5,000
predictor steps per variant, both variants), with its validation passes.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_train.py --out docs/benchmarks/train.json [--data data] [--device cuda]
    python benchmarks/bench_train.py --out docs/benchmarks/train.json --record-run RUN --command "toolsynth train ..."

``--record-run`` adds the actual wall time of a finished protocol run (its ``metrics.json``) to
the JSON, next to the projection, without timing anything.

Data are random tensors of the dataset's shapes; the meshes are the decoder's own outputs, so
the rasterizer sees stick-sized triangles as in training. Each figure is the median of
``--steps`` timed repetitions after ``--warmup``; the machine's load average is recorded
because the CPU machines are shared. Run it with ``OMP_WAIT_POLICY=PASSIVE`` on a shared machine:
with OpenMP's default spin-waiting, two threads competing with another busy process ran a
training step 5-10x slower.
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
from learning.train import TrainConfig, _set_mode, _trainable, adam, train_step
from sim.dataset.store import write_json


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


CPU_TIMES: dict[int, float] = {}


def _time(fn, device: torch.device, steps: int, warmup: int) -> float:
    """Median wall seconds of ``fn()``; the median process CPU seconds (all threads) go to
    ``CPU_TIMES[id(fn)]``: on a shared machine, CPU time / threads bounds the wall time the
    step would take with the cores to itself."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times, cpu = [], []
    for _ in range(steps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    CPU_TIMES[id(fn)] = statistics.median(cpu)
    return statistics.median(times)


def _timed(fn, device: torch.device, steps: int, warmup: int) -> dict[str, float]:
    """{"wall": median wall seconds, "cpu": median process CPU seconds}."""
    wall = _time(fn, device, steps, warmup)
    return {"wall": wall, "cpu": CPU_TIMES.pop(id(fn))}


def _step_fn(model: ToolSynthModel, stage: str, cfg: TrainConfig, batch):
    opt = adam(_trainable(model, stage), cfg.lr)

    def fn() -> None:
        _set_mode(model, stage)
        losses = train_step(model, batch, stage, cfg)
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        opt.step()
    return fn


def bench_data(data: Path, batch_size: int, n_batches: int) -> dict[str, float]:
    """Seconds per training batch read from a dataset split (``num_workers=0``: in the training process)."""
    from torch.utils.data import DataLoader

    from learning.data import EpochIndexed, StepBatchSampler
    from sim.dataset.torch_data import ToolTaskDataset

    ds = ToolTaskDataset(data / "train")
    loader = DataLoader(EpochIndexed(ds), batch_sampler=StepBatchSampler(len(ds), batch_size, 0, 0, n_batches + 2))
    it = iter(loader)
    next(it), next(it)  # open the shards
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in it:
        pass
    return {"wall": (time.perf_counter() - t0) / n_batches, "cpu": (time.process_time() - c0) / n_batches}


def bench(device: torch.device, steps: int, warmup: int, batch_size: int = 16, data: Path | None = None) -> dict:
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

    out["seconds_per_step"] = {st: _timed(_step_fn(model, st, cfg, batch), device, steps, warmup)
                               for st in ("recon", "task-driven", "task-unaware")}

    # components, forward + backward at batch 16
    model.train()
    for prm in model.parameters():
        prm.requires_grad_(True)
    rgb, sil = batch["view_rgb"][:, 0], batch["view_sil"][:, 0]
    x = torch.cat([rgb, sil], 1)
    with torch.no_grad():
        vertices = model.decoder(model.encode_tool(rgb, sil))
    v = vertices.clone().requires_grad_()
    z = torch.randn(batch_size, cfg.model.tool_encoder.latent, device=device)
    zz = torch.randn(batch_size, 768, device=device)
    xp = torch.rand(2 * batch_size, 4, s, s, device=device)
    paper_psi, paper_phi = paper.tool_encoder.to(device), paper.task_encoder.to(device)
    parts = {
        "psi": lambda: model.tool_encoder(x).sum().backward(),
        "psi_prime": lambda: model.decoder(z).sum().backward(),
        "rasterizer_32_silhouettes": lambda: multiview_iou_loss(model.silhouettes(v, batch["view_index"]),
                                                                batch["view_sil"]).backward(),
        "phi": lambda: model.task_encoder(batch["task_image"]).sum().backward(),
        "phi_paper": lambda: paper_phi(batch["task_image"]).sum().backward(),
        "sigma": lambda: model.classifier(zz).sum().backward(),
        "psi_paper_sized_one_view": lambda: paper_psi(xp[:batch_size]).sum().backward(),
        "psi_paper_sized_both_views": lambda: paper_psi(xp).sum().backward(),
    }
    out["seconds_forward_backward"] = {k: _timed(fn, device, steps, warmup) for k, fn in parts.items()}

    # validation, forward only, per item: reconstruction stage (psi, psi', 3 silhouettes) and predictor stages (+ phi, sigma)
    vb = _batch(cfg.val_batch_size, s, device, seed=1)
    reps = max(2, steps // 3)
    val = {"recon": _timed(lambda: evaluate(model, [vb], device, task=False), device, reps, 1),
           "predictor": _timed(lambda: evaluate(model, [vb], device), device, reps, 1)}
    out["validation_seconds_per_item"] = {k: {m: t / cfg.val_batch_size for m, t in v.items()} for k, v in val.items()}

    n_val_items = 2500  # validation split: 500 per type A-E (DESIGN §4)
    recon_items = cfg.recon_val_items or n_val_items
    pred_items = cfg.val_items or n_val_items
    n_recon_items = (cfg.recon_steps // cfg.recon_val_every) * recon_items + n_val_items  # + final full pass
    n_pred_items = 2 * ((cfg.predictor_steps // cfg.val_every) * pred_items + n_val_items)  # + best.pt on all items

    if data is not None:
        out["data_seconds_per_batch"] = bench_data(data, batch_size, 3 * steps)
    n_steps = cfg.recon_steps + 2 * cfg.predictor_steps

    def project(kind: str, scale: float) -> dict[str, float]:
        st, vi = out["seconds_per_step"], out["validation_seconds_per_item"]
        proj = {"recon_training": cfg.recon_steps * st["recon"][kind] * scale,
                "task_driven_training": cfg.predictor_steps * st["task-driven"][kind] * scale,
                "task_unaware_training": cfg.predictor_steps * st["task-unaware"][kind] * scale,
                "validation": (n_recon_items * vi["recon"][kind] + n_pred_items * vi["predictor"][kind]) * scale}
        if "data_seconds_per_batch" in out:  # single-threaded, so not divided by the threads
            per_item = out["data_seconds_per_batch"][kind] / batch_size
            proj["data_loading"] = (n_steps * batch_size + n_recon_items + n_pred_items) * per_item
        proj["total_minutes"] = sum(proj.values()) / 60
        return proj

    out["projected_protocol_seconds"] = {
        "from_wall_time": project("wall", 1.0),
        # lower bound for the same machine with no other load: CPU seconds spread over the threads
        "from_cpu_time_over_threads": project("cpu", 1.0 / torch.get_num_threads()),
    }
    out["protocol"] = {"recon_steps": cfg.recon_steps, "predictor_steps": cfg.predictor_steps,
                       "recon_val_every": cfg.recon_val_every, "recon_val_items": recon_items,
                       "val_every": cfg.val_every, "val_items": pred_items, "val_split_items": n_val_items,
                       "variants": 2}
    return out


def record_run(out: Path, run: Path, command: str, note: str = "", key: str = "actual_protocol") -> None:
    """Adds ``key`` (training seconds per stage of ``run``) to the benchmark JSON ``out``."""
    from learning.train import stage_seconds

    metrics = json.loads((run / "metrics.json").read_text())
    config = json.loads((run / "config.json").read_text())
    result = json.loads(out.read_text()) if out.is_file() else {}
    stages = stage_seconds(run)
    result[key] = {
        "command": command, "run": str(run), "device": metrics.get("device"),
        "recon_steps": config["recon_steps"], "predictor_steps": config["predictor_steps"],
        "training_seconds_per_stage": stages, "total_minutes": sum(stages.values()) / 60,
    }
    if note:
        result[key]["note"] = note
    write_json(out, result)
    print(json.dumps(result[key], indent=2))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/train.json"))
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=7)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--data", type=Path, default=None, help="dataset directory: also time reading training batches")
    p.add_argument("--record-run", type=Path, default=None, help="a finished run directory: record its wall time")
    p.add_argument("--command", default="", help="with --record-run: the command that made the run")
    p.add_argument("--note", default="", help="with --record-run: free text (e.g. how loaded the machine was)")
    p.add_argument("--key", default="actual_protocol", help="with --record-run: the JSON key it is recorded under")
    args = p.parse_args()
    if args.record_run is not None:
        record_run(args.out, args.record_run, args.command, args.note, args.key)
        return
    device = torch.device(args.device)
    load0 = os.getloadavg()
    result = {"device": str(device), "torch": torch.__version__, "threads": torch.get_num_threads(),
              "cpu_count": os.cpu_count(), "machine": platform.processor() or platform.machine(),
              "load_average_start": load0, "code_version": code_version(),
              "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}
    if device.type == "cuda":
        result["gpu"] = torch.cuda.get_device_name(device)
    result.update(bench(device, args.steps, args.warmup, data=args.data))
    result["load_average_end"] = os.getloadavg()
    if args.out.is_file():  # runs recorded earlier stay
        old = json.loads(args.out.read_text())
        result.update({k: v for k, v in old.items() if k.startswith("actual_protocol")})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
