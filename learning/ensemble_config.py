"""``EnsembleConfig``: the settings of ``toolsynth ensemble`` (``learning.ensemble``), without torch,
so the command line builds its flags from them quickly."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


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
