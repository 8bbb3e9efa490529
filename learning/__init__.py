"""The model of the paper (§3, appendix B; DESIGN §6): soft rasterizer, ψ ψ' φ σ, training,
tool selection, imagination and its baselines, and Table 1.

    from learning import ToolSynthModel, load_model, imagine, ImagineConfig

The names below are imported on first use, so that importing a torch-free module of the package
(the configs the command line reads its flags from) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from learning.checkpoint import load_model
    from learning.errors import LearningError
    from learning.imagination import ImagineConfig, imagine
    from learning.networks import ModelConfig, ToolSynthModel

_MODULES = {  # module: the names it exports
    "learning.checkpoint": ("load_model",),
    "learning.errors": ("LearningError",),
    "learning.imagination": ("ImagineConfig", "imagine"),
    "learning.networks": ("ModelConfig", "ToolSynthModel"),
}
_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}
__all__ = ["ImagineConfig", "LearningError", "ModelConfig", "ToolSynthModel", "imagine", "load_model"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
