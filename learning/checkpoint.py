"""Checkpoints: model weights with the step, configs, seed, data fingerprint and code version.

A checkpoint is a ``torch.save`` dict of plain types and tensors only, so it loads with
``weights_only=True`` (no code runs on load). Writes are atomic (temporary file in the same
folder, fsync, ``os.replace``): a kill mid-write leaves the previous file intact. Weights may
be stored in half precision for shipping (``half=True``); they are cast back to the model's
dtype on load. Training checkpoints also hold the optimizer state and the trainer's state for
resuming.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from learning.errors import LearningError
from sim.dataset.store import atomic_path, write_json  # the atomic writers; write_json re-exported
from toolsynth.version import code_version  # one definition of the recorded code version

__all__ = ["Checkpoint", "CheckpointError", "code_version", "load_checkpoint", "load_model", "load_weights",
           "save_checkpoint", "write_json"]

FORMAT = "toolsynth-checkpoint"
FORMAT_VERSION = 1
ENSEMBLE_STAGE = "sigma-ensemble"  # a file of extra σ only (``learning.ensemble``), not a whole model
MODEL_VARIANTS = ("task-driven", "task-unaware")  # the stages of a whole trained model (paper §4)
#: The types of a checkpoint's fields that are read as given (``load_checkpoint``).
_TYPES = {"step": int, "stage": str, "config": dict, "model_config": dict, "seed": int, "data_fingerprint": str,
          "code_version": str, "model": dict}
_REQUIRED = ("format", "format_version", *_TYPES)


class CheckpointError(LearningError):
    """A checkpoint is missing, unreadable, of another format, or does not fit the model."""


@dataclass
class Checkpoint:
    """The contents of a checkpoint file.

    Attributes:
      step: global training step the weights are from (reconstruction steps count first).
      stage: ``recon``, ``task-driven`` or ``task-unaware`` (a model), or ``ENSEMBLE_STAGE`` (a file
        of σ only, ``learning.ensemble``).
      config: the ``TrainConfig`` as a dict; model_config: the ``ModelConfig`` as a dict.
      seed: the training seed; data_fingerprint: the training set's fingerprint.
      code_version: ``toolsynth.version.code_version``: the commit, or the sources' digest outside a checkout.
      model: state dict; optimizer: optimizer state dict or None; trainer: resume state or None.
      metrics: validation metrics at ``step`` (may be empty).
      extras: named tensors that belong with the weights (e.g. the latent region a hardened σ
        imagines in, ``learning.hardening``); may be empty.
    """

    step: int
    stage: str
    config: dict[str, Any]
    model_config: dict[str, Any]
    seed: int
    data_fingerprint: str
    code_version: str
    model: dict[str, torch.Tensor]
    optimizer: dict[str, Any] | None = None
    trainer: dict[str, Any] | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    extras: dict[str, torch.Tensor] = field(default_factory=dict)


def shipped(t: torch.Tensor) -> torch.Tensor:
    """A weight as a half-precision checkpoint stores it: floating ones rounded to float16."""
    return t.half() if t.is_floating_point() else t


def save_checkpoint(path: str | os.PathLike, ckpt: Checkpoint, half: bool = False) -> Path:
    """Atomically writes ``ckpt`` to ``path``; ``half`` stores floating weights as float16."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = {k: (shipped(v.detach()) if half else v.detach()).cpu().contiguous() for k, v in ckpt.model.items()}
    payload = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "step": int(ckpt.step), "stage": ckpt.stage,
        "config": ckpt.config, "model_config": ckpt.model_config, "seed": int(ckpt.seed),
        "data_fingerprint": ckpt.data_fingerprint, "code_version": ckpt.code_version, "model": model,
        "half": bool(half), "optimizer": ckpt.optimizer, "trainer": ckpt.trainer, "metrics": dict(ckpt.metrics),
        "extras": {k: v.detach().cpu().contiguous() for k, v in ckpt.extras.items()},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Reads a checkpoint written by ``save_checkpoint``.

    Raises:
      CheckpointError: the file is missing, truncated or corrupt, not a toolsynth checkpoint,
        or of an unsupported format version.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        with open(path, "rb") as f:  # one file, however it is replaced meanwhile: checked, then read
            _check_records(path, f)
            f.seek(0)
            payload = torch.load(f, map_location=map_location, weights_only=True)
    except CheckpointError:
        raise
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for bad files
        reason = str(exc).splitlines()[0] if str(exc) else ""
        if "CUDA" in reason or "out of memory" in reason:  # the file may be fine; the device is not
            raise CheckpointError(f"{path} could not be loaded onto {map_location}: {type(exc).__name__}: {reason}") from exc
        if "weights_only" in reason:  # torch's advice to load unsafely does not apply to a file that is no checkpoint
            reason = "not a file that torch.load reads safely (weights_only=True)"
        raise CheckpointError(
            f"{path} is not a readable checkpoint (truncated or corrupt file, {path.stat().st_size} bytes): "
            f"{type(exc).__name__}: {reason}"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        got = sorted(payload)[:8] if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{path} is not a toolsynth checkpoint: expected a dict with format={FORMAT!r}, got {got}")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {payload.get('format_version')!r}; this code reads version {FORMAT_VERSION}"
        )
    missing = [k for k in _REQUIRED if k not in payload]
    if missing:
        raise CheckpointError(f"{path} lacks the checkpoint fields {missing}")
    wrong = [f"{k} ({type(payload[k]).__name__}, expected {t.__name__})" for k, t in _TYPES.items()
             if not isinstance(payload[k], t)]
    wrong += [f"model[{k!r}] ({type(v).__name__}, expected a tensor)" for k, v in payload["model"].items()
              if not isinstance(v, torch.Tensor)][:3] if isinstance(payload["model"], dict) else []
    if wrong:
        raise CheckpointError(f"{path} has checkpoint fields of the wrong type: {', '.join(wrong)}")
    return Checkpoint(
        step=payload["step"], stage=payload["stage"], config=payload["config"], model_config=payload["model_config"],
        seed=payload["seed"], data_fingerprint=payload["data_fingerprint"], code_version=payload["code_version"],
        model=payload["model"], optimizer=payload.get("optimizer"), trainer=payload.get("trainer"),
        metrics=payload.get("metrics") or {}, extras=payload.get("extras") or {},
    )


def _check_records(path: Path, f) -> None:
    """Raises unless every record of the checkpoint's zip archive (open as ``f``) matches its
    stored CRC-32: ``torch.load`` reads a damaged record without a word, into weights that may be
    NaN. (``torch.save`` writes the checksums unless ``torch.serialization.set_crc32_options(False)``,
    which this project never calls.)"""
    import zipfile

    try:
        with zipfile.ZipFile(f) as archive:
            bad = archive.testzip()
    except zipfile.BadZipFile:  # not an archive: torch's legacy format, which holds no checksums
        return
    if bad is not None:
        raise CheckpointError(f"{path} is corrupt: its record {bad} does not match the checksum stored with it "
                              f"(a damaged copy?); copy or train it again")


def load_weights(module: nn.Module, state: dict[str, torch.Tensor], source: str = "checkpoint") -> None:
    """Loads ``state`` into ``module`` strictly, casting to the module's dtypes (fp16 files)."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(v.shape)}" for k, v in own.items()
              if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or unexpected or shapes:
        raise CheckpointError(
            f"{source} does not fit this model (another architecture or config?): missing {missing[:5]}"
            f"{'...' if len(missing) > 5 else ''}, unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}, "
            f"shape mismatches {shapes[:3]}"
        )
    module.load_state_dict({k: state[k].to(dtype=own[k].dtype) for k in own})


def load_variant(path: str | os.PathLike, map_location: str | torch.device = "cpu"):
    """``load_model`` of a trained variant's checkpoint, frozen; refused for a reconstruction-stage
    or ensemble file. Returns (model, checkpoint)."""
    model, ckpt = load_model(path, map_location)
    if ckpt.stage not in MODEL_VARIANTS:
        raise CheckpointError(f"{path}: a {ckpt.stage!r} checkpoint; expected one of {list(MODEL_VARIANTS)}")
    return model.requires_grad_(False), ckpt


def weights_digest(model: nn.Module, skip: str | None = None) -> str:
    """SHA-256 of a model's weights in key order (those whose key starts with ``skip`` left out) as
    float32, floating ones first rounded to float16 as checkpoints ship them, so a file and its
    half-precision copy have one digest."""
    import hashlib

    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        if skip is None or not k.startswith(skip):
            h.update(k.encode())
            v = v.detach().cpu()
            h.update(shipped(v).float().contiguous().numpy().tobytes())
    return h.hexdigest()


def load_model(path: str | os.PathLike, map_location: str | torch.device = "cpu"):
    """A ``ToolSynthModel`` built from a checkpoint's model config with its weights (eval mode).

    Returns:
      (model, checkpoint).
    """
    from learning.networks import ModelConfig, ToolSynthModel

    ckpt = load_checkpoint(path, map_location)
    if ckpt.stage == ENSEMBLE_STAGE:
        raise CheckpointError(f"{path} is a σ ensemble file, not a model; give it with --sigmas next to "
                              f"{ckpt.config['ensemble']['checkpoint']}, the checkpoint it was built for")
    try:
        cfg = ModelConfig.from_dict(ckpt.model_config)
    except LearningError as exc:
        raise CheckpointError(f"{path}: its model config does not match this code: {exc}") from exc
    model = ToolSynthModel(cfg)
    load_weights(model, ckpt.model, str(path))
    return model.to(map_location).eval(), ckpt
