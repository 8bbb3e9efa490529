"""The model of the paper (§3, appendix B; DESIGN §6): soft rasterizer, ψ ψ' φ σ, training,
tool selection, imagination and its baselines, and Table 1.

    from learning import ToolSynthModel, load_model, imagine, ImagineConfig
"""

from learning.checkpoint import load_model
from learning.errors import LearningError
from learning.imagination import ImagineConfig, imagine
from learning.networks import ModelConfig, ToolSynthModel

__all__ = ["ImagineConfig", "LearningError", "ModelConfig", "ToolSynthModel", "imagine", "load_model"]
