"""Sharpening ψ' (an extension): the decoder alone trained on at a smaller rasterizer σ.

The curriculum trains ψ' on SoftRas' soft IoU at σ = 1e-4 NDC² (0.1 px² at 64 px), where a
silhouette bleeds past the mesh by up to a pixel (``learning.evaluate.EVAL_SIGMA``). Against
binary targets the decoder learns to shrink its meshes, which the sharp silhouette of the
held-out IoU, and the top-down polygon the 2D check judges, then show: decoded val tools cover a
median 80-85% of their true top-down area (``benchmarks/decoder_footprint.py``). Here ψ' alone is
trained on for a few thousand steps at a sharper σ (half the curriculum's by default) with a
cosine-decaying learning rate. ψ runs in eval mode, frozen, as in ``toolsynth eval``, and φ and σ
are untouched, so every encoding, every task score and tool selection stay bit for bit those of
the checkpoint; only the meshes decoded from a latent change. The step with the best held-out
validation IoU is kept (step 0, the checkpoint's own decoder, is a candidate).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset, Subset

from learning.checkpoint import (
    ENSEMBLE_STAGE,
    Checkpoint,
    CheckpointError,
    code_version,
    load_checkpoint,
    load_model,
    save_checkpoint,
    shipped,
    write_json,
)
from learning.config import field_defaults
from learning.data import EpochIndexed, StepBatchSampler, balanced_items, check_dataset, data_fingerprint, to_device
from learning.errors import LearningError
from learning.evaluate import evaluate
from learning.loop import Schedule, run_steps
from learning.refine_config import BEST, LATEST, MODEL, DecoderRefineConfig
from learning.train import adam, cosine_lr, decoder_loss
from learning.train_config import STAGES, resolve_device

log = logging.getLogger(__name__)
KEY = "decoder_refine"  # the checkpoint config entry that records a refinement
def refine_decoder(cfg: DecoderRefineConfig, train_set: Dataset, val_set: Dataset,
                   callback: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Trains ψ' of ``cfg.checkpoint`` (or resumes ``out/latest.pt``); writes ``out/model.pt`` and the
    ``also`` checkpoints with the selected ψ'. Returns the selection and validation metrics."""
    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    model, base = load_model(cfg.checkpoint, device)
    if base.stage not in STAGES[1:]:  # a predictor stage: its ψ is the one σ scores
        raise LearningError(f"{cfg.checkpoint}: a {base.stage!r} checkpoint; expected one of {list(STAGES[1:])}")
    if KEY in base.config:
        raise LearningError(f"{cfg.checkpoint}: its ψ' was refined already ({base.config[KEY]}); refine the "
                            f"checkpoint it came from")
    others = [_same_encoder(base, p) for p in cfg.also]
    inputs = {Path(p).resolve() for p in (cfg.checkpoint, *cfg.also)}
    clobbered = [str(out / n) for n in (MODEL, *(p.name for p in cfg.also)) if (out / n).resolve() in inputs]
    if clobbered:
        raise LearningError(f"--out {out}: the refined checkpoints {clobbered} would overwrite their own inputs; "
                            f"give another --out")
    check_dataset(train_set, model.cfg.view_size, "train split")
    fingerprint = data_fingerprint(train_set)
    if fingerprint != base.data_fingerprint:
        raise LearningError(f"{cfg.checkpoint} was trained on data {base.data_fingerprint}; {cfg.data}/train is "
                            f"{fingerprint}")
    model.requires_grad_(False)
    params = list(model.decoder.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = adam(params, cfg.lr)
    step, state = 0, {"best_iou": -math.inf, "best_step": -1, "seconds": 0.0, "history": []}
    if (out / LATEST).is_file():
        step, state = _resume(out / LATEST, base, cfg.settings(), model, opt, device)
        log.info("resuming at step %d of %d", step, cfg.steps)
        best = load_checkpoint(out / BEST, "cpu") if (out / BEST).is_file() else None
        if best is not None and best.config[KEY]["step"] > state["best_step"] and "iou_heldout" in best.metrics:
            # a kill between a validation's best.pt and its latest.pt (as in learning.train)
            state.update(best_iou=best.metrics["iou_heldout"], best_step=best.config[KEY]["step"])

    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tensorboard"), purge_step=step or None)  # drop steps a resume replays
    try:
        held = Subset(val_set, balanced_items(val_set, cfg.val_items))
        _train(cfg, model, base, opt, train_set, held, device, step, state, writer, callback)
    finally:
        if writer is not None:
            writer.close()
    best = load_checkpoint(out / BEST, device)
    model.load_state_dict({k: v.to(device) for k, v in best.model.items()})
    final = _held_out(model, Subset(val_set, balanced_items(val_set, cfg.final_val_items)), device)
    decoder = {k: v for k, v in best.model.items() if k.startswith("decoder.")}
    written = []
    for src, ck in [(cfg.checkpoint, base), *zip(cfg.also, others)]:
        path = out / (MODEL if src == cfg.checkpoint else Path(src).name)
        refined = Checkpoint(ck.step, ck.stage, ck.config | {KEY: best.config[KEY]}, ck.model_config, ck.seed,
                             ck.data_fingerprint, code_version(), ck.model | decoder,
                             metrics=ck.metrics | {f"refined_{k}": v for k, v in final.items()}, extras=ck.extras)
        written.append(str(save_checkpoint(path, refined, half=True)))
    result = {"best_step": best.config[KEY]["step"], "seconds": state["seconds"], "val": final,
              "history": state["history"], "checkpoints": written}
    write_json(out / "refine.json", result)
    return result


def _train(cfg: DecoderRefineConfig, model, base: Checkpoint, opt: torch.optim.Optimizer, train_set: Dataset,
           held: Dataset, device: torch.device, step: int, state: dict, writer,
           callback: Callable[[int], None] | None) -> None:
    """Steps ``step`` .. ``cfg.steps``: validation (and ``best.pt``) every ``val_every``, ``latest.pt``
    every ``checkpoint_every`` and after every validation; ``state`` is updated in place."""
    out, settings = Path(cfg.out), cfg.settings()

    def scalars(kind: str, values: dict, at: int) -> None:
        if writer is not None:
            for k, v in values.items():
                writer.add_scalar(f"refine/{kind}/{k}", float(v), at)

    def validate(at: int) -> None:
        metrics = _held_out(model, held, device)
        state["history"].append({"step": at, **metrics})
        scalars("val", metrics, at)
        log.info("refine-decoder step %d validation: %s", at, {k: round(v, 4) for k, v in metrics.items()})
        if metrics["iou_heldout"] > state["best_iou"]:
            state.update(best_iou=metrics["iou_heldout"], best_step=at)
            save_checkpoint(out / BEST, _refined(base, model, settings, at, state))

    if step == 0:
        validate(0)
    if step >= cfg.steps:
        return

    def losses(raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        model.eval()
        model.decoder.train()
        return _losses(model, to_device(raw, device), cfg)

    sampler = StepBatchSampler(len(train_set), cfg.batch_size, cfg.seed, step, cfg.steps)  # type: ignore[arg-type]
    run_steps("refine-decoder", DataLoader(EpochIndexed(train_set), batch_sampler=sampler, num_workers=cfg.num_workers),
              step, Schedule(cfg.steps, cfg.log_every, cfg.val_every, cfg.checkpoint_every), opt,
              lambda at: cosine_lr(cfg.lr, at, cfg.steps), losses, "recon", state,
              scalars=lambda values, at: scalars("train", values, at), validate=validate,
              save=lambda at: save_checkpoint(out / LATEST, _refined(base, model, settings, at, state, opt)),
              after=callback)


def _same_encoder(base: Checkpoint, path: Path) -> Checkpoint:
    other = load_checkpoint(path)
    if other.stage == ENSEMBLE_STAGE:
        raise LearningError(f"--also {path} is a σ ensemble file (toolsynth ensemble), not a model; give the "
                            f"checkpoints it was built from")
    if KEY in other.config:
        raise LearningError(f"--also {path}: its ψ' was refined already; give the checkpoint it came from")
    psi = [k for k in base.model if k.startswith("tool_encoder.")]
    same = other.model_config == base.model_config and all(
        k in other.model and torch.equal(shipped(other.model[k]).cpu(), shipped(base.model[k]).cpu()) for k in psi)
    if not same:
        raise LearningError(f"--also {path}: its ψ differs from that of the refined checkpoint, so the refined ψ' "
                            f"would decode other latents; give checkpoints of the same variant")
    return other


def _losses(model, batch: dict[str, torch.Tensor], cfg: DecoderRefineConfig) -> dict[str, torch.Tensor]:
    with torch.no_grad():
        z = model.encode_tool(batch["view_rgb"][:, 0], batch["view_sil"][:, 0])
    return decoder_loss(model, z, batch, cfg.lambda_laplacian, cfg.lambda_flatten, sigma=cfg.sigma_px2)


def _held_out(model, dataset: Dataset, device: torch.device) -> dict[str, float]:
    metrics, _ = evaluate(model, DataLoader(dataset, batch_size=64), device, task=False)
    return metrics


def _refined(base: Checkpoint, model, settings: dict, step: int, state: dict,
             opt: torch.optim.Optimizer | None = None) -> Checkpoint:
    record = settings | {"step": step, "base_code_version": base.code_version}
    return Checkpoint(base.step, base.stage, base.config | {KEY: record}, base.model_config, base.seed,
                      base.data_fingerprint, code_version(), model.state_dict(),
                      optimizer=opt.state_dict() if opt else None, trainer=dict(state) if opt else None,
                      metrics=dict(state["history"][-1]) if state["history"] else {}, extras=base.extras)


def _resume(path: Path, base: Checkpoint, settings: dict, model, opt, device) -> tuple[int, dict]:
    ck = load_checkpoint(path, device)
    if KEY not in ck.config or ck.optimizer is None or ck.trainer is None:
        raise CheckpointError(f"{path} is not the resumable state of a refine-decoder run; give another --out")
    old = {k: v for k, v in field_defaults(DecoderRefineConfig).items() if k in settings}  # fields added since
    old |= {k: v for k, v in ck.config[KEY].items() if k not in ("step", "base_code_version")}
    differ = {k: (old.get(k), settings.get(k)) for k in set(old) | set(settings) if old.get(k) != settings.get(k)}
    identity = ("stage", "step", "seed", "data_fingerprint")
    same_base = ([getattr(ck, k) for k in identity] == [getattr(base, k) for k in identity]
                 and {k: v for k, v in ck.config.items() if k != KEY} == base.config)
    if differ or not same_base:
        raise CheckpointError(f"{path}: this run refines another checkpoint or has other settings (setting: "
                              f"(there, now) {differ}; its checkpoint: {ck.stage} step {ck.step}, seed {ck.seed}, data "
                              f"{ck.data_fingerprint}); resume with the same flags and checkpoint, or a new --out")
    model.load_state_dict({k: v.to(device) for k, v in ck.model.items()})
    opt.load_state_dict(ck.optimizer)
    return int(ck.config[KEY]["step"]), ck.trainer
