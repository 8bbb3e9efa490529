"""Training curriculum of the paper (§4 "Model Training", appendix B; DESIGN §6).

Stages, each in its own folder of the run directory, each resumable from ``latest.pt``:

1. ``recon``: psi + psi' on L_recon for ``recon_steps`` (10,000), shared by both variants.
2. ``task-driven``: from the recon weights, ``predictor_steps`` (5,000) of L_recon + L_task
   (paper eq. 4) on psi, psi', phi, sigma: the task gradient reaches psi.
   ``task-unaware``: the same steps of L_task on phi, sigma; psi and psi' frozen (eval mode).
   Both variants see the same batches. Each keeps ``best.pt``, the weights with the lowest
   validation task loss (paper §4), and ships them as ``model.pt`` in half precision.

Steps are global: predictor steps run from ``recon_steps`` to ``recon_steps + predictor_steps``.
A fresh Adam (lr 1e-4, appendix B) starts each stage.

Extensions: ``init`` trains one variant on from a checkpoint of it (no reconstruction stage;
its steps count on from the checkpoint's); ``recon_from`` takes psi and psi' from a checkpoint
in place of the reconstruction stage, with phi and sigma fresh (the predictor stages of
another phi or sigma without re-running the reconstruction); and ``lr_schedule = "cosine"``
takes each stage's learning rate to 0 over its steps.
"""

from __future__ import annotations

import json
import logging
import math
import time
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
    load_weights,
    save_checkpoint,
    write_json,
)
from learning.config import from_dict, to_dict
from learning.data import (
    EpochIndexed,
    StepBatchSampler,
    balanced_items,
    check_dataset,
    data_fingerprint,
    to_device,
)
from learning.errors import LearningError
from learning.evaluate import evaluate, image_grid
from learning.loop import Schedule, run_steps
from learning.losses import reconstruction_loss, task_loss
from learning.networks import ToolSynthModel
from learning.train_config import STAGES, TRAIN_VARIANTS, TrainConfig, resolve_device

log = logging.getLogger(__name__)
__all__ = ["STAGES", "TRAIN_VARIANTS", "TrainConfig", "adam", "cosine_lr", "decoder_loss", "resolve_device", "stage_lr",
           "stage_seconds", "train", "train_step"]

PSI_PREFIXES = ("tool_encoder.", "decoder.")  # ψ and ψ' in a ToolSynthModel's state dict
#: Fields that may change when a run is resumed (they do not change what is computed).
_RESUMABLE_CHANGES = {"device", "num_workers", "resume", "tensorboard", "log_every", "out"}


def train_step(model: ToolSynthModel, batch: dict[str, torch.Tensor], stage: str, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """Losses of one batch for ``stage`` (no backward). ``total`` is the loss to minimise."""
    rgb, sil = batch["view_rgb"], batch["view_sil"]
    out: dict[str, torch.Tensor] = {}
    if stage == "task-unaware":
        with torch.no_grad():
            z_tool = model.encode_tool(rgb[:, 0], sil[:, 0])
    else:
        z_tool = model.encode_tool(rgb[:, 0], sil[:, 0])
    total = torch.zeros((), device=rgb.device)
    if stage == "recon" or (stage == "task-driven" and cfg.recon_in_predictor):
        rec = decoder_loss(model, z_tool, batch, cfg.lambda_laplacian, cfg.lambda_flatten)
        out.update(rec)
        total = total + rec["recon"]
    if stage != "recon":
        logits = model.logits(model.encode_task(batch["task_image"]), z_tool)
        out["task"] = task_loss(logits, batch["label"])
        out["acc"] = (logits.argmax(1) == batch["label"].round().long()).float().mean()
        total = total + out["task"]
    out["total"] = total
    return out


def decoder_loss(model: ToolSynthModel, z_tool: torch.Tensor, batch: dict[str, torch.Tensor], lambda_laplacian: float,
                 lambda_flatten: float, sigma: float | None = None) -> dict[str, torch.Tensor]:
    """L_recon of ψ'(z_tool) against the batch's view silhouettes, rendered at ``sigma`` [px²]
    (default: the model's training sharpness)."""
    vertices = model.decoder(z_tool)
    pred = model.silhouettes(vertices, batch["view_index"], sigma=sigma)
    return reconstruction_loss(pred, batch["view_sil"][:, :, 0], vertices, model.decoder.laplacian,
                               model.decoder.quads, lambda_laplacian, lambda_flatten)


def _trainable(model: ToolSynthModel, stage: str) -> list[torch.nn.Parameter]:
    nets = {"recon": [model.tool_encoder, model.decoder],
            "task-driven": [model.tool_encoder, model.decoder, model.task_encoder, model.classifier],
            "task-unaware": [model.task_encoder, model.classifier]}[stage]
    for p in model.parameters():
        p.requires_grad_(False)
    params = [p for net in nets for p in net.parameters()]
    for p in params:
        p.requires_grad_(True)
    return params


def adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam (appendix B). The fused kernel where torch has it: the same update, 3.4x less CPU time
    than the default per-parameter loop for our 9.3 M parameters (15 vs 51 ms, 2 cores)."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


def cosine_lr(lr: float, step: int, steps: int) -> float:
    """The learning rate of step ``step`` (0-based) of ``steps``: ``lr`` decayed to 0 on a half cosine,
    lr · (1 + cos(π · step / steps)) / 2."""
    return 0.5 * lr * (1.0 + math.cos(math.pi * step / steps))


def stage_lr(cfg: TrainConfig, done: int, steps: int) -> float:
    """Learning rate of a stage's step after ``done`` of its ``steps``: ``cfg.lr`` throughout, or
    with ``lr_schedule = "cosine"`` ``cosine_lr``, from lr down towards 0."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    return cosine_lr(cfg.lr, done, steps)


def _set_mode(model: ToolSynthModel, stage: str) -> None:
    model.train()
    if stage == "task-unaware":  # frozen psi keeps its BatchNorm statistics
        model.tool_encoder.eval()
        model.decoder.eval()


class _Run:
    """Shared state of one ``train`` call."""

    def __init__(self, cfg: TrainConfig, train_set: Dataset, val_set: Dataset,
                 callback: Callable[[str, int], None] | None) -> None:
        self.cfg, self.train_set, self.val_set, self.callback = cfg, train_set, val_set, callback
        self.out = Path(cfg.out)
        check_dataset(train_set, cfg.model.view_size, "train split")
        check_dataset(val_set, cfg.model.view_size, "val split")
        self.device = resolve_device(cfg.device)
        self.fingerprint = data_fingerprint(train_set)
        self.val_fingerprint = data_fingerprint(val_set)  # best.pt is chosen on it: a resume must keep it
        self.code = code_version()
        self.writers: dict[str, Any] = {}

    def _writer(self, stage: str, purge_step: int | None = None):
        """The stage's TensorBoard writer (``out/tensorboard/<stage>``; None without ``tensorboard``).
        A resumed stage passes the first step it runs again: what a killed run logged from there
        on is dropped, as the resume logs it again."""
        if self.cfg.tensorboard and stage not in self.writers:
            from torch.utils.tensorboard import SummaryWriter

            self.writers[stage] = SummaryWriter(str(self.out / "tensorboard" / stage), purge_step=purge_step)
        return self.writers.get(stage)

    def close(self) -> None:
        for w in self.writers.values():
            w.close()

    def _loader(self, dataset: Dataset, **kw: Any) -> DataLoader:
        return DataLoader(dataset, num_workers=self.cfg.num_workers, pin_memory=self.device.type == "cuda",
                          persistent_workers=False, **kw)

    def validate(self, model: ToolSynthModel, stage: str, step: int, items: int, tag: str = "val") -> dict[str, float]:
        """Metrics on ``items`` val items, logged as ``<stage>/<tag>/*`` (the final report on more
        items than during training: ``final_val``)."""
        subset = Subset(self.val_set, balanced_items(self.val_set, items))
        loader = self._loader(subset, batch_size=self.cfg.val_batch_size, shuffle=False)
        t0 = time.perf_counter()
        metrics, images = evaluate(model, loader, self.device, task=stage != "recon",
                                   select_scenarios=self.cfg.select_scenarios)
        metrics["seconds"] = time.perf_counter() - t0
        if stage != "recon" and math.isnan(metrics["task_loss"]):  # best.pt would be chosen on nothing
            raise LearningError(f"{stage}: the {len(subset)} validation items hold no task of the types "
                                f"{list(self.cfg.select_scenarios)} that best.pt is chosen on; give more --val-items "
                                f"(and --final-val-items) or other --select-scenarios")
        w = self._writer(stage)
        if w is not None:
            for k, v in metrics.items():
                if not k.startswith("n_"):
                    w.add_scalar(f"{stage}/{tag}/{k}", v, step)
            w.add_image(f"{stage}/{tag}/input_pred_target", image_grid(images), step)
        what = "validation" if tag == "val" else f"final validation of the kept step, on {len(subset)} items"
        log.info("%s step %d %s: %s", stage, step, what, {k: round(v, 4) for k, v in metrics.items()})
        return metrics

    def _checkpoint(self, model: ToolSynthModel, stage: str, step: int, opt: torch.optim.Optimizer | None,
                    trainer: dict[str, Any] | None, metrics: dict[str, float] | None = None) -> Checkpoint:
        return Checkpoint(step=step, stage=stage, config=to_dict(self.cfg), model_config=to_dict(self.cfg.model),
                          seed=self.cfg.seed, data_fingerprint=self.fingerprint, code_version=self.code,
                          model=model.state_dict(), optimizer=opt.state_dict() if opt else None, trainer=trainer,
                          metrics=metrics or {})

    def _check_resumable(self, path: Path, ck: Checkpoint) -> None:
        """A stage checkpoint a resume continues from or skips on must be this run's: the same
        config (but for ``_RESUMABLE_CHANGES``), train data and, for its choice of ``best.pt``, val data."""
        if ck.data_fingerprint != self.fingerprint:
            raise CheckpointError(f"{path} was trained on data {ck.data_fingerprint}, now given {self.fingerprint}; "
                                  f"use another --out or --no-resume")
        diff = _config_changes(ck.config, self.cfg)
        if diff:
            raise CheckpointError(f"{path} comes from a run with another config (fields {diff} differ); "
                                  f"use another --out, or --no-resume to start over")
        val = (ck.trainer or {}).get("val_fingerprint", self.val_fingerprint)  # not recorded before: as now
        if val != self.val_fingerprint:
            raise CheckpointError(f"{path} chose its best step on val data {val}, now given {self.val_fingerprint}; "
                                  f"give the same --data, or use another --out or --no-resume")

    def _resume_state(self, path: Path, model: ToolSynthModel, opt: torch.optim.Optimizer) -> tuple[int, dict]:
        ck = load_checkpoint(path, self.device)
        self._check_resumable(path, ck)
        load_weights(model, ck.model, str(path))
        if ck.optimizer is None or ck.trainer is None:
            raise CheckpointError(f"{path} has no optimizer / trainer state to resume from")
        opt.load_state_dict(ck.optimizer)
        return ck.step, ck.trainer

    def recon_from(self, path: Path) -> Path:
        """``recon/final.pt`` as the reconstruction stage would leave it, with the ψ and ψ' of the
        checkpoint at ``path``: the stage's fresh weights (seed ``cfg.seed``) elsewhere."""
        cfg, final = self.cfg, self.out / "recon" / "final.pt"
        if cfg.resume and final.is_file():
            self._check_resumable(final, load_checkpoint(final))
            return final
        ck = _flagged_load("--recon-from", path, self.device)
        if ck.stage == ENSEMBLE_STAGE:
            raise CheckpointError(f"--recon-from {path} is a σ ensemble file, not a model; give a checkpoint of "
                                  f"the curriculum, e.g. {ck.config['ensemble']['checkpoint']}")
        if ck.data_fingerprint != self.fingerprint:
            raise CheckpointError(f"--recon-from {path} was trained on data {ck.data_fingerprint}, "
                                  f"now given {self.fingerprint}")
        mine = to_dict(cfg.model)
        diff = [k for k in ("tool_encoder", "decoder") if ck.model_config.get(k) != mine[k]]
        if diff:
            raise CheckpointError(f"--recon-from {path} has another {' and '.join(diff)} config than this run")
        torch.manual_seed(cfg.seed)
        model = ToolSynthModel(cfg.model).to(self.device)
        state = model.state_dict()
        missing = sorted(k for k in state if k.startswith(PSI_PREFIXES) and k not in ck.model)
        if missing:
            raise CheckpointError(f"--recon-from {path} ({ck.stage!r}) lacks ψ / ψ' weights: {missing[:3]}")
        state.update({k: v.to(state[k].dtype) for k, v in ck.model.items() if k.startswith(PSI_PREFIXES)})
        model.load_state_dict(state)
        save_checkpoint(final, self._checkpoint(model, "recon", cfg.recon_steps, None, None))
        log.info("recon: ψ and ψ' from %s (%s, step %d)", path, ck.stage, ck.step)
        return final

    def stage(self, stage: str, init: Path | None, begin: int | None = None) -> Path:
        """Runs (or resumes, or skips when done) one stage from the weights of ``init`` (None: fresh
        ones) and global step ``begin`` (None: the curriculum's); returns its final checkpoint."""
        cfg, sdir = self.cfg, self.out / stage
        final = sdir / "final.pt"
        if cfg.resume and final.is_file():
            self._check_resumable(final, load_checkpoint(final))
            log.info("%s: already finished (%s)", stage, final)
            return final
        if begin is None:
            begin = 0 if stage == "recon" else cfg.recon_steps
        end = begin + (cfg.recon_steps if stage == "recon" else cfg.predictor_steps)
        torch.manual_seed(cfg.seed)
        model = ToolSynthModel(cfg.model).to(self.device)
        if init is not None:  # read before a start over, which may delete the file it came from
            load_weights(model, load_checkpoint(init, self.device).model, str(init))
        if not cfg.resume:  # start over: files of an earlier run must not be mistaken for this one's
            for name in ("latest.pt", "best.pt", "final.pt", "model.pt"):
                (sdir / name).unlink(missing_ok=True)
        opt = adam(_trainable(model, stage), cfg.lr)
        step, state = begin, {"best_loss": math.inf, "best_step": -1, "seconds": 0.0,
                              "val_fingerprint": self.val_fingerprint}
        latest = sdir / "latest.pt"
        if cfg.resume and latest.is_file():
            step, state = self._resume_state(latest, model, opt)
            log.info("%s: resuming at step %d from %s", stage, step, latest)
            best = load_checkpoint(sdir / "best.pt", "cpu") if (sdir / "best.pt").is_file() else None
            if best is not None and best.step > state["best_step"] and "task_loss" in best.metrics:
                # a kill between a validation's best.pt and its latest.pt: the replayed step's loss may
                # differ in its last bits (CUDA), so the best so far is the one best.pt holds
                state.update(best_loss=best.metrics["task_loss"], best_step=best.step)
        sampler = StepBatchSampler(len(self.train_set), cfg.batch_size, cfg.seed, step, end)  # type: ignore[arg-type]
        val_every = cfg.recon_val_every if stage == "recon" else cfg.val_every
        val_items = cfg.recon_val_items if stage == "recon" else cfg.val_items
        w = self._writer(stage, purge_step=step + 1 if step > begin else None)

        def losses(raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
            _set_mode(model, stage)
            return train_step(model, to_device(raw, self.device), stage, cfg)

        def scalars(values: dict[str, torch.Tensor], at: int) -> None:
            if w is not None:
                for k, v in values.items():
                    w.add_scalar(f"{stage}/train/{k}", float(v), at)
                w.add_scalar(f"{stage}/train/seconds_total", state["seconds"], at)

        def validate(at: int) -> None:
            metrics = self.validate(model, stage, at, val_items)
            if stage != "recon" and metrics["task_loss"] < state["best_loss"]:
                state.update(best_loss=metrics["task_loss"], best_step=at)
                save_checkpoint(sdir / "best.pt", self._checkpoint(model, stage, at, None, None, metrics))

        step = run_steps(stage, self._loader(EpochIndexed(self.train_set), batch_sampler=sampler), step,
                         Schedule(end, cfg.log_every, val_every, cfg.checkpoint_every, begin), opt,
                         lambda at: stage_lr(cfg, at - begin, end - begin), losses, "total", state,
                         scalars=scalars, validate=validate,
                         save=lambda at: save_checkpoint(latest, self._checkpoint(model, stage, at, opt, state)),
                         after=None if self.callback is None else lambda at: self.callback(stage, at))
        if stage != "recon" and not (sdir / "best.pt").is_file():  # no step ran (predictor_steps = 0)
            metrics = self.validate(model, stage, step, val_items)
            state.update(best_loss=metrics["task_loss"], best_step=step)
            save_checkpoint(sdir / "best.pt", self._checkpoint(model, stage, step, None, None, metrics))
        save_checkpoint(final, self._checkpoint(model, stage, step, None, state))
        return final

    def finish_variant(self, variant: str, seconds: float) -> dict[str, Any]:
        """Evaluates ``best.pt`` on the validation set (``final_val_items``) and ships it as ``model.pt`` (fp16)."""
        sdir = self.out / variant
        ck = load_checkpoint(sdir / "best.pt", self.device)
        model = ToolSynthModel(self.cfg.model).to(self.device)
        load_weights(model, ck.model, str(sdir / "best.pt"))
        metrics = self.validate(model, variant, ck.step, self.cfg.final_val_items, "final_val")
        ck.metrics = metrics
        save_checkpoint(sdir / "model.pt", ck, half=True)
        final = load_checkpoint(sdir / "final.pt")
        return {"best_step": ck.step, "train_seconds": final.trainer["seconds"] if final.trainer else None,
                "stage_seconds": seconds, **metrics}


def stage_seconds(run: Path) -> dict[str, float]:
    """Seconds each finished stage of the run directory ``run`` spent in its steps and
    validations, summed over resumes (``final.pt``'s trainer state)."""
    out = {}
    for stage in STAGES:
        path = Path(run) / stage / "final.pt"
        if path.is_file():
            out[stage] = float((load_checkpoint(path).trainer or {}).get("seconds", math.nan))
    return out


def _differing(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The sorted keys whose values differ between two config dicts (missing counts as None)."""
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def _config_changes(old: dict[str, Any], cfg: TrainConfig) -> list[str]:
    """The fields of a run's recorded config that ``cfg`` changes and a resume may not (fields
    added since the run started take their defaults)."""
    old = to_dict(from_dict(TrainConfig, TrainConfig.upgrade(old)))
    return [k for k in _differing(old, to_dict(cfg)) if k not in _RESUMABLE_CHANGES]


def _check_run_dir(cfg: TrainConfig, out: Path) -> None:
    """Writes ``out/config.json``, unless ``out`` holds checkpoints of a run with another config.
    A run that stopped before its first checkpoint (a refused ``--init``, say) leaves nothing to
    resume, so its config is replaced. A start over (``--no-resume``) first removes the earlier
    run's stage checkpoints, but for an ``--init`` or ``--recon-from`` among them, which its stage
    reads before it removes them."""
    path = out / "config.json"
    started = any(any((out / stage).glob("[!.]*.pt")) for stage in STAGES)
    if cfg.resume and path.is_file() and started:
        try:
            recorded = json.loads(path.read_text())
            if not isinstance(recorded, dict):
                raise TypeError(f"a JSON {type(recorded).__name__}, not an object of TrainConfig fields")
            diff = _config_changes(recorded, cfg)
        except (LearningError, OSError, ValueError, TypeError) as exc:
            raise LearningError(f"{path} is not a config this code can resume ({exc}); use another --out") from exc
        if diff:
            raise LearningError(f"{out} holds a run with another config (fields {diff} differ); "
                                f"use another --out, or --no-resume to start over")
    if not cfg.resume:  # a later resume must not take them for this run's
        inputs = {Path(p).resolve() for p in (cfg.init, cfg.recon_from) if p}
        for stage in STAGES:
            for f in (out / stage).glob("[!.]*.pt"):
                if f.resolve() not in inputs:
                    f.unlink()
        (out / "metrics.json").unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, to_dict(cfg))


def _flagged_load(flag: str, path, map_location="cpu") -> Checkpoint:
    """``load_checkpoint`` whose errors name the flag that gave the file."""
    try:
        return load_checkpoint(path, map_location)
    except CheckpointError as exc:
        raise CheckpointError(f"{flag}: {exc}") from None


def _check_init(cfg: TrainConfig, fingerprint: str) -> int:
    """The step of ``cfg.init`` once it is known to fit the run: a checkpoint of ``cfg.variant``,
    trained on the same data, with the same model config."""
    ck = _flagged_load("--init", cfg.init)
    if ck.stage != cfg.variant:
        raise CheckpointError(f"--init {cfg.init} is a {ck.stage!r} checkpoint; --variant is {cfg.variant!r}")
    if ck.data_fingerprint != fingerprint:
        raise CheckpointError(f"--init {cfg.init} was trained on data {ck.data_fingerprint}, now given {fingerprint}")
    diff = _differing(ck.model_config, to_dict(cfg.model))
    if diff:
        raise CheckpointError(f"--init {cfg.init} has another model config (fields {diff} differ)")
    return ck.step


def train(cfg: TrainConfig, train_set: Dataset, val_set: Dataset,
          callback: Callable[[str, int], None] | None = None) -> dict[str, Any]:
    """Runs the curriculum of ``cfg`` into ``cfg.out``; resumes whatever a killed run left.

    Args:
      train_set, val_set: datasets of the batch contract (``learning.data``); val_set should hold
        all five types (E is reported, never used for selection unless in ``select_scenarios``).
      callback: called as ``callback(stage, step)`` after every step (progress, tests).

    Returns:
      metrics per variant (``best_step``, ``iou_heldout``, ``task_loss``, ``acc``, ``acc_A`` ..
      ``acc_E``; ``train_seconds``, the stage's training time over all its resumes, and
      ``stage_seconds``, this call's) plus ``data_fingerprint``, ``code_version``, ``device``,
      ``seconds``, and the ``recon`` validation metrics and ``recon_seconds`` (or, with ``init``, its
      path and step); also written to ``<out>/metrics.json``.
    """
    out = Path(cfg.out)
    run = _Run(cfg, train_set, val_set, callback)  # checks the data before anything is written
    _check_run_dir(cfg, out)
    log.info("training %s on %s: %d train / %d val items, data %s", cfg.variant, run.device, len(train_set),  # type: ignore[arg-type]
             len(val_set), run.fingerprint)  # type: ignore[arg-type]
    try:
        t0 = time.perf_counter()
        results: dict[str, Any] = {"data_fingerprint": run.fingerprint, "code_version": run.code,
                                   "device": str(run.device)}
        if cfg.init:
            init, begin = Path(cfg.init), _check_init(cfg, run.fingerprint)
            results["init"] = {"path": cfg.init, "step": begin}
        else:
            init = run.recon_from(Path(cfg.recon_from)) if cfg.recon_from else run.stage("recon", None)
            begin = None
            results["recon_seconds"] = time.perf_counter() - t0
            rck = load_checkpoint(init)
            model = ToolSynthModel(cfg.model).to(run.device)
            load_weights(model, rck.model, str(init))
            results["recon"] = run.validate(model, "recon", rck.step, cfg.final_val_items, "final_val")
        for variant in (("task-driven", "task-unaware") if cfg.variant == "both" else (cfg.variant,)):
            t1 = time.perf_counter()
            run.stage(variant, init, begin)
            results[variant] = run.finish_variant(variant, time.perf_counter() - t1)
        results["seconds"] = time.perf_counter() - t0
    finally:
        run.close()
    write_json(out / "metrics.json", results)
    return results
