"""``EnsembleConfig``: the settings of ``toolsynth ensemble`` (``learning.ensemble``), without torch,
so the command line builds its flags from them quickly."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from learning.errors import LearningError


@dataclass(frozen=True)
class EnsembleConfig:
    """``toolsynth ensemble`` options.

    Attributes:
      checkpoint: the checkpoint whose ψ, ψ', φ and σ the ensemble extends (its σ comes first).
      members: checkpoints whose σ join it, hardened from it (``toolsynth harden`` rounds).
      out: the ensemble file to write (.pt), for ``--sigmas`` of eval, imagine and demo.
    """

    checkpoint: Path
    members: tuple[Path, ...]
    out: Path

    def __post_init__(self) -> None:
        if Path(self.out).suffix != ".pt":  # not a dataset's manifest or another file given by mistake
            raise LearningError(f"--out {self.out}: an ensemble file is a checkpoint; give a path ending in .pt")
        if Path(self.out).resolve() in {Path(p).resolve() for p in (self.checkpoint, *self.members)}:
            raise LearningError(f"--out {self.out} is one of the ensemble's own inputs; give another file")
