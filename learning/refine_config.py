"""``DecoderRefineConfig``: the settings of ``toolsynth refine-decoder`` (``learning.decoder_refine``),
without torch, so the command line builds its flags from them quickly."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from learning.config import to_dict
from learning.errors import LearningError
from learning.train_config import LAMBDA_FLATTEN, LAMBDA_LAPLACIAN

LATEST, BEST, MODEL = "latest.pt", "best.pt", "model.pt"


@dataclass(frozen=True)
class DecoderRefineConfig:
    """``toolsynth refine-decoder`` options.

    Attributes:
      checkpoint: a task-driven or task-unaware checkpoint (``toolsynth train``'s ``model.pt``) whose
        ψ' is refined.
      data: dataset root (its ``train`` split trains ψ', ``val`` selects and reports).
      out: run directory: ``latest.pt`` (resumable), ``best.pt``, ``refine.json`` and ``model.pt``, the
        checkpoint with the selected ψ' (float16).
      also: other checkpoints with the same ψ (e.g. a hardened one of the same variant) that get the
        selected ψ' too, written as ``out/<name>``.
      steps: decoder training steps.
      batch_size: appendix B: 16.
      lr: Adam's starting learning rate, decayed to 0 on a cosine over ``steps`` (appendix B trains at
        1e-4; this, ``sigma_px2`` and ``steps`` were chosen on val, ``assets/checkpoints/README.md``).
      sigma_px2: rasterizer sharpness while training [px²] (the curriculum's is 0.1 at 64 px; 0.003 is
        too sharp for the gradients to reach).
      lambda_laplacian, lambda_flatten: regulariser weights (SoftRas' defaults, as ``toolsynth train``).
      val_every: steps between validations (selection).
      val_items: stratified validation items per validation (0 = all).
      final_val_items: validation items for the metrics of the written checkpoints (0 = all).
      seed: batch order.
      device: auto (CUDA when present), cpu, cuda or cuda:N.
      num_workers: DataLoader worker processes.
      checkpoint_every: steps between resumable checkpoints.
      log_every: steps between progress lines (and TensorBoard training scalars).
      tensorboard: write training and validation scalars under ``out/tensorboard``.
    """

    checkpoint: Path
    data: Path
    out: Path
    also: tuple[Path, ...] = ()
    steps: int = 3000
    batch_size: int = 16
    lr: float = 3e-4
    sigma_px2: float = 0.05
    lambda_laplacian: float = LAMBDA_LAPLACIAN
    lambda_flatten: float = LAMBDA_FLATTEN
    val_every: int = 500
    val_items: int = 500
    final_val_items: int = 0
    seed: int = 0
    device: str = "auto"
    num_workers: int = 0
    checkpoint_every: int = 250
    log_every: int = 100
    tensorboard: bool = True

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "val_every", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise LearningError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("val_items", "final_val_items", "num_workers"):
            if getattr(self, name) < 0:
                raise LearningError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        if not (0 < self.lr < math.inf and 0 < self.sigma_px2 < math.inf):
            raise LearningError(f"--lr and --sigma-px2 must be positive and finite, got {self.lr}, {self.sigma_px2}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise LearningError(f"--seed must be an int >= 0, got {self.seed!r}")
        object.__setattr__(self, "also", tuple(Path(p) for p in self.also))
        names = [p.name for p in self.also]
        clash = sorted({n for n in names if n in (LATEST, BEST, MODEL) or names.count(n) > 1})
        if clash:
            raise LearningError(f"--also: refined copies are written as <out>/<file name>; the names {clash} repeat "
                                f"or are the run's own {[LATEST, BEST, MODEL]}; copy those checkpoints to other names")

    def settings(self) -> dict[str, Any]:
        """What decides the refined weights (recorded in checkpoints; a resume must match it)."""
        return {k: v for k, v in to_dict(self).items()
                if k not in ("checkpoint", "data", "out", "also", "device", "num_workers", "log_every", "tensorboard",
                             "checkpoint_every", "final_val_items")}
