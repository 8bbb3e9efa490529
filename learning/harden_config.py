"""``HardenConfig``: the settings of ``toolsynth harden`` (``learning.hardening``), without torch,
so the command line builds its flags from them quickly."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from learning.errors import LearningError
from learning.imagine_config import check_region
from learning.train_config import check_device

DEFAULT_SNAPSHOTS = (30, 100, 300, 1000)  # imagination steps judged per instance, besides its final latent
# settings a resumed run may change: more rounds, the worker count, and where the files lie (a run
# folder, dataset or checkpoint may be moved or renamed; the checkpoint is matched by its identity)
MOVABLE = ("rounds", "checkpoint", "data", "out", "workers")


@dataclass(frozen=True)
class HardenConfig:
    """``toolsynth harden`` options.

    Attributes:
      checkpoint: a task-driven or task-unaware checkpoint whose σ is hardened; a hardened one
        hardens on, and its own hardening settings are kept under ``previous_hardening``.
      data: dataset root (its ``train`` split is imagined and replayed, ``val`` is reported).
      out: run directory: ``round<k>.pt`` after every round, ``hardened.pt`` at the end, the last
        round with its weights in float16 for shipping, as ``toolsynth train``'s ``model.pt`` (with
        principal coordinates, each also stores them in its ``extras``, so the hardened σ can be
        used where no dataset is at hand, as in ``toolsynth demo``).
      rounds: imagine-judge-fine-tune rounds.
      items: infeasible training items imagined per round (new items every round).
      max_steps: imagination budget per round (Adam, γ 0.997, as ``toolsynth eval``).
      imagine_lr: imagination step size (paper §4: 0.01 on z_T).
      latent_region, latent_space: where imagination steps, as ``toolsynth eval``'s options of the
        same names (mine with the settings the hardened σ will be evaluated with).
      snapshots: steps whose latents are judged, with each instance's final latent (the default
        schedule stops at ``max_steps``; steps given must lie in 1..max_steps).
      steps: σ fine-tuning steps per round.
      batch_size: fine-tuning batch (paper appendix B trains with 16; larger here since only σ's
        small MLP runs, on precomputed embeddings).
      lr: fine-tuning learning rate (appendix B: Adam, 1e-4).
      real_share: share of every batch drawn from the dataset's own (task, tool) pairs.
      real_items: training items whose real pairs are replayed (stratified over type x label).
      val_items: validation items on which σ's accuracy on real tools is reported per round.
      seed: item order and batch draws.
      device: auto (CUDA when present), cpu, cuda or cuda:N.
      workers: processes that judge the imagined latents (1 = this one); the labels are the same
        for any number.
    """

    checkpoint: Path
    data: Path
    out: Path
    rounds: int = 4
    items: int = 1000
    max_steps: int = 2000
    imagine_lr: float = 0.01
    latent_region: float = 0.0
    latent_space: str = "z"
    snapshots: tuple[int, ...] = DEFAULT_SNAPSHOTS
    steps: int = 1000
    batch_size: int = 64
    lr: float = 1e-4
    real_share: float = 0.5
    real_items: int = 4000
    val_items: int = 1000
    seed: int = 0
    device: str = "auto"
    workers: int = 1

    def __post_init__(self) -> None:
        for name in ("rounds", "workers", "items", "max_steps", "steps", "batch_size", "real_items", "val_items"):
            if getattr(self, name) < 1:
                raise LearningError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise LearningError(f"--seed must be an int >= 0, got {self.seed!r}")
        check_device(self.device)
        if self.snapshots == DEFAULT_SNAPSHOTS:  # the default schedule, cut at a smaller budget
            object.__setattr__(self, "snapshots", tuple(s for s in DEFAULT_SNAPSHOTS if s <= self.max_steps))
        if not all(1 <= s <= self.max_steps for s in self.snapshots):  # step 0 is the warm start, not imagined
            raise LearningError(f"--snapshots must be steps in 1..--max-steps ({self.max_steps}), got "
                                f"{list(self.snapshots)}")
        if not 0 <= self.real_share < 1:
            raise LearningError(f"--real-share must be in [0, 1), got {self.real_share}")
        if not (0 < self.lr < math.inf and 0 < self.imagine_lr < math.inf):
            raise LearningError(f"--lr and --imagine-lr must be positive and finite, got {self.lr}, {self.imagine_lr}")
        check_region(self.latent_region, self.latent_space)
        object.__setattr__(self, "snapshots", tuple(sorted({int(s) for s in self.snapshots})))
