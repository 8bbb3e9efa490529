"""``TrainConfig``: the training protocol, defaults = the paper's (§4, appendix B; DESIGN §6).
No torch at import, so the command line builds its flags quickly (``toolsynth train --help``)."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from learning.errors import LearningError
from learning.model_config import MeshDecoderConfig, ModelConfig, ToolEncoderConfig
from learning.template import TemplateConfig
from sim.dataset.splits import SPLITS
from sim.specs import SCENARIO_TYPES

if TYPE_CHECKING:
    import torch

TRAIN_VARIANTS = ("task-driven", "task-unaware", "both")  # what train trains: one variant or both
LR_SCHEDULES = ("constant", "cosine")
STAGES = ("recon", "task-driven", "task-unaware")
#: SoftRas ``examples/recon/train.py`` LAMBDA_LAPLACIAN, the Laplacian regulariser's weight.
LAMBDA_LAPLACIAN = 5e-3
#: SoftRas ``examples/recon/train.py`` LAMBDA_FLATTEN, the flatten regulariser's weight.
LAMBDA_FLATTEN = 5e-4


def check_device(device: str) -> None:
    """Raises unless ``device`` is ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` (``--device``)."""
    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", str(device)):
        raise LearningError(f"--device must be auto, cpu, cuda or cuda:N, got {device!r}")


def resolve_device(device: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; otherwise ``cpu``, ``cuda`` or ``cuda:N``."""
    import torch

    check_device(device)
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise LearningError(f"device {device!r} was asked for but CUDA is not available; use --device auto or cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and dev.index is not None:
        if dev.index >= torch.cuda.device_count():
            raise LearningError(f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s), "
                                f"cuda:0 to cuda:{torch.cuda.device_count() - 1}")
        torch.cuda.set_device(dev)  # the current device too, so pinned memory and new tensors go there
    return dev


def _h(text: str, choices: tuple[str, ...] = ()) -> dict:
    return {"help": text, "choices": choices} if choices else {"help": text}


@dataclass(frozen=True)
class TrainConfig:
    """The curriculum of ``learning.train``. Defaults follow the paper; ``tiny()`` is for tests."""

    out: str = field(default="runs/train", metadata=_h("run directory (checkpoints, TensorBoard, metrics.json)"))
    variant: str = field(default="both", metadata=_h("which variants to train", TRAIN_VARIANTS))
    recon_steps: int = field(default=10_000, metadata=_h("reconstruction pre-training steps (paper §4: 10,000)"))
    predictor_steps: int = field(default=5_000, metadata=_h("predictor steps per variant (paper §4: 5,000)"))
    batch_size: int = field(default=16, metadata=_h("appendix B: 16"))
    lr: float = field(default=1e-4, metadata=_h("Adam learning rate (appendix B: 1e-4)"))
    lr_schedule: str = field(default="constant", metadata=_h(
        "the paper keeps the rate constant, cosine takes it to 0 over each stage's steps (an extension)", LR_SCHEDULES))
    init: str = field(default="", metadata=_h(
        "a task-driven or task-unaware checkpoint of --variant to train on: its weights start the predictor stage in "
        "place of the reconstruction stage, which is skipped, and the steps count on from its step (an extension)"))
    recon_from: str = field(default="", metadata=_h(
        "a checkpoint whose ψ and ψ' start the predictor stage in place of the reconstruction stage, which is skipped; "
        "φ and σ start fresh, so the stage runs as after its own reconstruction stage, for example with another φ "
        "(an extension)"))
    lambda_laplacian: float = field(default=LAMBDA_LAPLACIAN, metadata=_h("SoftRas default 5e-3"))
    lambda_flatten: float = field(default=LAMBDA_FLATTEN, metadata=_h("SoftRas default 5e-4"))
    recon_in_predictor: bool = field(default=True, metadata=_h("task-driven predictor loss = L_recon + L_task (eq. 4)"))
    seed: int = field(default=0, metadata=_h("seed of the weights, the batch order and the training pairs' input "
                                             "views (the validation views are the same for every seed)"))
    device: str = field(default="auto", metadata=_h("auto (CUDA when present), cpu, cuda, cuda:N"))
    num_workers: int = field(default=0, metadata=_h("DataLoader worker processes"))
    val_every: int = field(default=500, metadata=_h("predictor steps between validations (checkpoint selection)"))
    val_items: int = field(default=1_000, metadata=_h(
        "validation items (stratified over type x label) per predictor validation, 0 = all; the paper does "
        "not say how often it validated; 1,000 of the 2,500 keeps selection to ~5% of the run; the chosen "
        "checkpoint is then evaluated on all"))
    recon_val_every: int = field(default=2_000, metadata=_h("reconstruction steps between validations"))
    recon_val_items: int = field(default=500, metadata=_h("validation items per reconstruction validation (0 = all)"))
    final_val_items: int = field(default=0, metadata=_h("validation items for the final evaluation of each selected "
                                                        "checkpoint (0 = all)"))
    val_batch_size: int = field(default=64, metadata=_h("batch size of validation passes"))
    select_scenarios: tuple[str, ...] = field(
        default=SPLITS["train"].types, metadata=_h("scenario types whose validation task loss selects checkpoints; "
                                                  "the train split's by default: E is held out from training "
                                                  "(DESIGN §4)", SCENARIO_TYPES))
    checkpoint_every: int = field(default=250, metadata=_h("steps between resumable checkpoints (latest.pt)"))
    log_every: int = field(default=50, metadata=_h("steps between log lines"))
    tensorboard: bool = field(default=True, metadata=_h("write TensorBoard scalars and image grids to --out"))
    resume: bool = field(default=True, metadata=_h("continue a killed run found in --out"))
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        if self.variant not in TRAIN_VARIANTS:
            raise LearningError(f"TrainConfig.variant must be one of {list(TRAIN_VARIANTS)}, got {self.variant!r}")
        for name in ("recon_steps", "predictor_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise LearningError(f"TrainConfig.{name} must be an int >= 0, got {v!r}")
        for name in ("batch_size", "val_every", "recon_val_every", "val_batch_size", "checkpoint_every", "log_every"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise LearningError(f"TrainConfig.{name} must be a positive int, got {v!r}")
        for name in ("num_workers", "val_items", "recon_val_items", "final_val_items", "seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise LearningError(f"TrainConfig.{name} must be an int >= 0, got {v!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise LearningError(f"TrainConfig.lr_schedule must be one of {list(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        if self.init and self.variant == "both":
            raise LearningError(f"TrainConfig.init ({self.init}) trains on one variant's checkpoint; set "
                                f"TrainConfig.variant to task-driven or task-unaware, not 'both'")
        if self.init and self.recon_from:
            raise LearningError(f"TrainConfig.init ({self.init}) and TrainConfig.recon_from ({self.recon_from}) both "
                                f"replace the reconstruction stage; give one")
        if not 0 < self.lr < math.inf:
            raise LearningError(f"TrainConfig.lr must be positive and finite, got {self.lr!r}")
        if not (0 <= self.lambda_laplacian < math.inf and 0 <= self.lambda_flatten < math.inf):
            raise LearningError(f"TrainConfig.lambda_laplacian and TrainConfig.lambda_flatten must be finite and "
                                f">= 0, got {self.lambda_laplacian!r}, {self.lambda_flatten!r}")
        sel = self.select_scenarios
        if (isinstance(sel, str) or not sel or not all(s in SCENARIO_TYPES for s in sel)
                or len(set(sel)) != len(sel)):
            raise LearningError(f"TrainConfig.select_scenarios must be distinct scenario types out of "
                                f"{list(SCENARIO_TYPES)}, got {sel!r}")
        check_device(self.device)
        object.__setattr__(self, "select_scenarios", tuple(self.select_scenarios))

    @staticmethod
    def upgrade(d: dict) -> dict:
        """A config dict as written before ``select_scenarios`` took letters (it held the types'
        indices), in today's form; other dicts unchanged."""
        sel = d.get("select_scenarios")
        if isinstance(sel, list) and all(isinstance(s, int) and 0 <= s < len(SCENARIO_TYPES) for s in sel):
            return {**d, "select_scenarios": [SCENARIO_TYPES[s] for s in sel]}
        return d

    @staticmethod
    def tiny(out: str, view_size: int = 64, **changes: object) -> TrainConfig:
        """A few steps of every stage on a small model: end to end in seconds on a CPU (tests, smoke runs)."""
        model = ModelConfig(
            ToolEncoderConfig(image_size=view_size, channels=(8, 16, 32), hidden=(64,), latent=32),
            MeshDecoderConfig(latent=32, hidden=(64,), template=TemplateConfig(segments=(3, 9, 1))),
        )
        base = TrainConfig(out=out, recon_steps=20, predictor_steps=10, batch_size=4, lr=3e-4, val_every=5,
                           val_items=16, recon_val_every=10, recon_val_items=8, final_val_items=32, val_batch_size=8,
                           checkpoint_every=5,
                           log_every=5, model=model)
        return dataclasses.replace(base, **changes)  # type: ignore[arg-type]
