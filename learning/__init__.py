"""The model of the paper (§3, appendix B; DESIGN §6): soft rasterizer, ψ ψ' φ σ, training,
tool selection, imagination and its baselines, and Table 1.

    from learning import ToolSynthModel, load_model, imagine, ImagineConfig

The names below are imported on first use, so that importing a torch-free module of the package
(the configs the command line reads its flags from) does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolsynth.lazy import lazy_exports

if TYPE_CHECKING:
    from learning.checkpoint import load_model
    from learning.errors import LearningError
    from learning.imagination import imagine
    from learning.imagine_config import ImagineConfig
    from learning.model_config import ModelConfig
    from learning.networks import ToolSynthModel

_MODULES = {  # module: the names it exports
    "learning.checkpoint": ("load_model",),
    "learning.errors": ("LearningError",),
    "learning.imagination": ("imagine",),
    "learning.imagine_config": ("ImagineConfig",),
    "learning.model_config": ("ModelConfig",),
    "learning.networks": ("ToolSynthModel",),
}
__all__ = ["ImagineConfig", "LearningError", "ModelConfig", "ToolSynthModel", "imagine", "load_model"]
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
