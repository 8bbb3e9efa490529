"""The configs of the paper's networks (``learning.networks``): psi, psi', phi and the whole model,
with their sizes. Plain dataclasses without torch, so the command line builds its flags from them
quickly (``toolsynth train --help``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from learning.config import from_dict, to_dict
from learning.errors import LearningError
from learning.template import TemplateConfig
from models.cameras import IMAGE_SIZE  # the dataset's tool views, pooled down to ToolEncoderConfig.image_size

TOOL_LATENT = 512  # paper §3 / SoftRas Encoder dim_out: z_T in R^512
TASK_LATENT = 256  # appendix B: the last conv has 256 channels, z_G in R^256
TASK_IMAGE_SIZE = 128  # appendix A: 128 x 128 images; phi's 5 stride-2 convs + 4x4 conv need it
N_CAMERAS = 13  # dataset views: 12 tool views then the top-down view (models.cameras)
TASK_CHANNELS = (16, 32, 64, 64, 128)  # appendix B: phi's five blocks


def _ints(name: str, values: tuple[int, ...], min_len: int) -> None:
    if len(values) < min_len or not all(isinstance(v, int) and v > 0 for v in values):
        raise LearningError(f"{name} must be at least {min_len} positive ints, got {values!r}")


@dataclass(frozen=True)
class ToolEncoderConfig:
    """psi. SoftRas' encoder is 3 convs (64, 128, 256; 5x5, stride 2, BN, ReLU) then FC
    16,384 -> 1,024 -> 1,024 -> 512 (19.4 M parameters, ``paper()``). Our default departs:

    - a quarter of the conv channels (16, 32, 64) and a 4th stride-2 conv (128): the FC input
      drops from 16,384 to 2,048 (those 16.8 M weights were 87% of psi). Forward + backward at
      batch 16 on the 2 CPU cores: 0.45 CPU-s for SoftRas' encoder on one view, 0.12 with
      channels (32, 64, 128, 128), 0.05 with ours (``benchmarks/bench_train.py``); tool views
      are plain textured sticks on an empty background, far simpler than ShapeNet renders;
    - one hidden FC layer (1,024) instead of two, which keeps the shipped checkpoint (psi, psi',
      phi, sigma in fp16) under 20 MB;
    - no ReLU on z_T: z_T is optimised freely by activation maximisation (paper §3.2, eq. 5), so
      it lives in R^512 (eq. 1) rather than the positive orthant.
    """

    image_size: int = field(default=64, metadata={"help": "psi: side of the tool views it reads [px]"})
    channels: tuple[int, ...] = field(default=(16, 32, 64, 128),
                                      metadata={"help": "psi: output channels of its stride-2 5x5 convs"})
    hidden: tuple[int, ...] = field(default=(1024,), metadata={"help": "psi: hidden fully connected layer sizes"})
    latent: int = field(default=TOOL_LATENT, metadata={"help": "size of z_T (paper: 512)"})
    relu_latent: bool = field(default=False, metadata={"help": "psi: ReLU on z_T, as SoftRas' encoder"})

    def __post_init__(self) -> None:
        _ints("ToolEncoderConfig.channels", self.channels, 1)
        _ints("ToolEncoderConfig.hidden", self.hidden, 0)
        if isinstance(self.image_size, int) and self.image_size > 0 and IMAGE_SIZE % self.image_size:
            raise LearningError(f"ToolEncoderConfig.image_size must divide the dataset's {IMAGE_SIZE} px tool views "
                                f"(they are pooled down to it), got {self.image_size}")
        side = self.image_size / 2 ** len(self.channels)
        if not (isinstance(self.image_size, int) and side >= 1 and side == int(side)):
            raise LearningError(
                f"ToolEncoderConfig.image_size must be divisible by 2^{len(self.channels)} (one halving per conv), "
                f"got {self.image_size!r}"
            )

    @staticmethod
    def paper(image_size: int = 64) -> ToolEncoderConfig:
        """SoftRas' encoder as published (``examples/recon/models.py`` Encoder)."""
        return ToolEncoderConfig(image_size, (64, 128, 256), (1024, 1024), TOOL_LATENT, relu_latent=True)


@dataclass(frozen=True)
class MeshDecoderConfig:
    """psi'. SoftRas' decoder: FC 512 -> 1,024 -> 2,048 -> (3 V + 3), NMR's octant
    parametrisation. Departures: hidden (1,024, 1,024), which with the 512-vertex box template
    makes the decoder 3.2 M parameters instead of 6.6 M (SoftRas' sizes on its 642-vertex
    sphere, ``paper()``) or 5.7 M (SoftRas' sizes on our template): the checkpoint budget; the output box is
    anisotropic and metric (``bound``, half sizes [m]) instead of SoftRas' [-0.5, 0.5]^3.

    Attributes:
      bound: (3,) half sizes of the box every vertex stays in [m]: the tool cameras' 0.75 m
        frame in x, y (``models.cameras.TOOL_VIEW_EXTENT``) and 3 cm in z (tools are <= 3 cm
        thick, sim.specs); the template must lie strictly inside it.
      centroid_scale, bias_scale: SoftRas ``Decoder`` defaults (0.1, 1.0).
    """

    latent: int = field(default=TOOL_LATENT, metadata={"help": "psi': size of the z_T it decodes"})
    hidden: tuple[int, ...] = field(default=(1024, 1024), metadata={"help": "psi': hidden fully connected layer sizes"})
    template: TemplateConfig = field(default_factory=TemplateConfig)
    bound: tuple[float, float, float] = field(default=(0.375, 0.375, 0.03), metadata={
        "help": "psi': half sizes (x y z) of the box every decoded vertex stays in [m]"})
    centroid_scale: float = field(default=0.1, metadata={"help": "psi': scale of the predicted centroid (SoftRas)"})
    bias_scale: float = field(default=1.0, metadata={"help": "psi': scale of the per-vertex offsets (SoftRas)"})

    def __post_init__(self) -> None:
        _ints("MeshDecoderConfig.hidden", self.hidden, 1)
        for name in ("centroid_scale", "bias_scale"):
            if not 0 < getattr(self, name) < math.inf:
                raise LearningError(f"MeshDecoderConfig.{name} must be positive and finite, got {getattr(self, name)!r}")
        if len(self.bound) != 3 or not all(0 < b < math.inf for b in self.bound):
            raise LearningError(f"MeshDecoderConfig.bound must be three positive half sizes [m], got {self.bound!r}")
        if any(h >= b for h, b in zip(self.template.half_extents, self.bound)):
            raise LearningError(
                f"template half extents {self.template.half_extents} m must lie inside the decoder bound {self.bound} m"
            )

    @staticmethod
    def paper() -> MeshDecoderConfig:
        """SoftRas' hidden sizes (1,024, 2,048) on the SoftRas-like 642-vertex sphere."""
        return MeshDecoderConfig(hidden=(1024, 2048), template=TemplateConfig(kind="ellipsoid"))


@dataclass(frozen=True)
class TaskEncoderConfig:
    """phi. Appendix B: five blocks of (5x5 conv stride 1 pad 2, 5x5 conv stride 2 pad 2) with
    16, 32, 64, 64, 128 channels, then a 4x4 conv to 256, ELU after every conv (``paper()``).

    Our default departs: the stride-1 convs of the first three blocks, at 128, 64 and 32 px, are
    dropped (``same_convs`` = (0, 0, 0, 1, 1)). They were 64% of phi's multiply-adds, and phi was
    most of a predictor step: forward + backward at batch 16 on the 2 CPU cores takes 0.11 s
    instead of 0.37 s, and the whole protocol 64 min instead of 110-117 min
    (``benchmarks/bench_train.py``). Every stride-2 5x5 conv still sees every pixel, and task
    images are flat lines, boxes and a dot on an empty table. On val (sampler version 1) the A-D
    accuracy stays within 0.6 points; E, never trained on, drops 2-8 points
    (``assets/checkpoints/sampler-v1/README.md``).

    Attributes:
      same_convs: per block, how many 5x5 stride-1 convs come before its stride-2 conv.
      norm: a normalisation layer between every block conv and its ELU: ``none`` (appendix B,
        the default), ``group`` (GroupNorm, 8 groups) or ``batch`` (BatchNorm, as SoftRas' encoder
        uses). An extension: with ``group``, the predictor stage's 5,000 steps reach 95.2 / 95.35%
        val accuracy on A-D instead of 93.45 / 92.65% (``assets/checkpoints/README.md``).
      coords: two channels appended to the task image, each pixel's x and y in [-1, 1] (CoordConv,
        Liu et al. 2018, "An intriguing failing of convolutional neural networks and the CoordConv
        solution"), so the first conv sees where on the table it looks. An extension; appendix B
        has none. It does not lift B's accuracy (``assets/checkpoints/README.md``).
    """

    NORMS = ("none", "group", "batch")

    same_convs: tuple[int, ...] = field(default=(0, 0, 0, 1, 1), metadata={
        "help": "phi: stride-1 convs before each of the five stride-2 convs (appendix B: 1 1 1 1 1)"})
    norm: str = field(default="none", metadata={
        "help": "phi: normalisation after every block conv: none (appendix B), group (GroupNorm, 8 groups) or batch",
        "choices": NORMS})
    coords: bool = field(default=False, metadata={
        "help": "phi: append each pixel's x and y in [-1, 1] as two input channels (CoordConv; appendix B: none)"})

    def __post_init__(self) -> None:
        n = len(TASK_CHANNELS)
        if len(self.same_convs) != n or not all(isinstance(k, int) and k >= 0 for k in self.same_convs):
            raise LearningError(f"TaskEncoderConfig.same_convs must be {n} ints >= 0 (one per block), "
                                f"got {self.same_convs!r}")
        if self.norm not in self.NORMS:
            raise LearningError(f"TaskEncoderConfig.norm must be one of {list(self.NORMS)}, got {self.norm!r}")

    @staticmethod
    def paper() -> TaskEncoderConfig:
        """Appendix B: one stride-1 conv in every block."""
        return TaskEncoderConfig((1, 1, 1, 1, 1))


@dataclass(frozen=True)
class ModelConfig:
    """The whole model. ``sigma_ndc`` is SoftRas' rasterizer sharpness in NDC^2
    (``examples/recon/train.py`` SIGMA_VAL = 1e-4)."""

    tool_encoder: ToolEncoderConfig = field(default_factory=ToolEncoderConfig)
    decoder: MeshDecoderConfig = field(default_factory=MeshDecoderConfig)
    sigma_ndc: float = field(default=1e-4, metadata={
        "help": "soft rasterizer sharpness in NDC^2 (SoftRas: 1e-4; smaller is sharper)"})
    task_encoder: TaskEncoderConfig = field(default_factory=TaskEncoderConfig)

    def __post_init__(self) -> None:
        if self.decoder.latent != self.tool_encoder.latent:
            raise LearningError(
                f"MeshDecoderConfig.latent ({self.decoder.latent}) must equal ToolEncoderConfig.latent "
                f"({self.tool_encoder.latent}): ψ' decodes ψ's latent"
            )
        if not 0 < self.sigma_ndc < math.inf:
            raise LearningError(f"ModelConfig.sigma_ndc must be positive and finite [NDC^2], got {self.sigma_ndc!r}")

    @property
    def view_size(self) -> int:
        return self.tool_encoder.image_size

    @staticmethod
    def paper() -> ModelConfig:
        return ModelConfig(ToolEncoderConfig.paper(), MeshDecoderConfig.paper(), task_encoder=TaskEncoderConfig.paper())

    @staticmethod
    def from_dict(d: dict) -> ModelConfig:
        """``to_dict`` output back to a config. A dict without ``task_encoder`` was written before
        phi was configurable, when it was always the paper's."""
        return from_dict(ModelConfig, {"task_encoder": to_dict(TaskEncoderConfig.paper()), **d})
