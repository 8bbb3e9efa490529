"""Imagination's settings (``learning.imagination``, ``learning.latent``): plain dataclasses and
checks without torch, so the command line builds its flags from them quickly."""

from __future__ import annotations

import math
from dataclasses import dataclass

from learning.errors import LearningError

METHODS = ("gradient", "random-walk")
OPTIMIZERS = ("adam", "sgd")
RANDOM_WALK_SCALES = ("gradient", "matched")


@dataclass(frozen=True)
class ImagineConfig:
    """Activation-maximisation settings.

    Attributes:
      method: ``gradient`` (the model's imagination) or ``random-walk`` (the baseline).
      optimizer: how the gradient method steps: ``adam`` (appendix B: "All experiments are
        performed in PyTorch, using the ADAM optimiser"; state kept per instance) or ``sgd``
        (z <- z - η g).
      lr: step size η (paper §4: 0.01).
      max_steps: step budget S (paper §4: 10,000).
      threshold: stop once σ's success probability reaches γ (paper §4: 0.997).
      snapshots: steps at which z_T is recorded for evolution figures (plus the final step); steps
        past ``max_steps`` are never reached.
      seed: seed of the random walk's draws.
      random_walk_scale: the random walk's per-dimension step scale: ``gradient``, η |∂L/∂z_T|
        (paper §4, as the module docstring reads it), or ``matched``, the magnitude of the step
        ``optimizer`` would take from the same gradients (an extension; with ``sgd`` the same).
      verify_every: an extension, 0 = off (the paper): every this many steps (step 0 included, the
        last step not, whose tool is judged at the end anyway), judge the tool each instance still
        below γ has reached with the 2D check on its decoded mesh (``verify`` of
        ``learning.imagination.imagine``), and stop the instances whose tool passes.
    """

    method: str = "gradient"
    lr: float = 0.01
    max_steps: int = 10_000
    threshold: float = 0.997
    snapshots: tuple[int, ...] = (0, 10, 30, 100, 300, 1000, 3000, 10_000)
    seed: int = 0
    optimizer: str = "adam"
    random_walk_scale: str = "gradient"
    verify_every: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise LearningError(f"ImagineConfig.method must be one of {list(METHODS)}, got {self.method!r}")
        if self.optimizer not in OPTIMIZERS:
            raise LearningError(f"ImagineConfig.optimizer must be one of {list(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.random_walk_scale not in RANDOM_WALK_SCALES:
            raise LearningError(f"ImagineConfig.random_walk_scale must be one of {list(RANDOM_WALK_SCALES)}, "
                                f"got {self.random_walk_scale!r}")
        if not 0 < self.lr < math.inf:
            raise LearningError(f"ImagineConfig.lr must be positive and finite, got {self.lr}")
        for name in ("max_steps", "seed", "verify_every"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise LearningError(f"ImagineConfig.{name} must be an int >= 0, got {v!r}")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.snapshots):
            raise LearningError(f"ImagineConfig.snapshots must be steps (ints >= 0), got {self.snapshots!r}")
        if not 0 < self.threshold <= 1:
            raise LearningError(f"ImagineConfig.threshold must be in (0, 1], got {self.threshold}")


LATENT_SPACES = ("z", "principal")


def check_verify_margin(margin: float, verify_every: int) -> None:
    """Raises unless ``--verify-margin`` is a length [m] >= 0 given with ``--verify-every``."""
    if not (isinstance(margin, int | float) and 0 <= margin < math.inf):
        raise LearningError(f"--verify-margin must be >= 0 and finite [m], got {margin!r}")
    if margin and not verify_every:
        raise LearningError("--verify-margin grows the obstacles for the check on the way; give --verify-every too")


def check_region(latent_region: float | None, latent_space: str | None) -> None:
    """Raises unless (``--latent-region``, ``--latent-space``) name a region (see ``EvalConfig``);
    None, a value not yet known (``toolsynth eval`` takes it from the checkpoints), passes."""
    if latent_region is not None and not 0 <= latent_region <= 1:
        raise LearningError(f"--latent-region must be 0 (off) or in (0, 1], got {latent_region}")
    if latent_space is not None and latent_space not in LATENT_SPACES:
        raise LearningError(f"--latent-space must be one of {list(LATENT_SPACES)}, got {latent_space!r}")
    if latent_space == "principal" and latent_region is not None and not latent_region:
        raise LearningError("--latent-space principal needs --latent-region in (0, 1]: the share of the "
                            "training latents' variance whose axes are stepped (1 = all)")
