"""The paper's networks (§3, appendix B; DESIGN §6): psi, psi', phi, sigma and the model holding them.

- psi ``ToolEncoder``: 64 x 64 RGB + silhouette (4 channels) -> z_T (512), SoftRas' encoder
  (Liu et al. 2019, ``examples/recon/models.py``) with measured departures (``ToolEncoderConfig``).
- psi' ``MeshDecoder``: z_T -> vertices of a deformed template [m] (SoftRas / NMR decoder).
- phi ``TaskEncoder``: appendix B with one measured departure (``TaskEncoderConfig``); 128 x 128
  task image -> z_G (256).
- sigma ``Classifier``: exactly appendix B; MLP 768 -> 1024 -> 512 -> 2 over h_cat = [z_G, z_T].

Measured sizes and costs (``benchmarks/bench_train.py``, ``docs/benchmarks/train.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from learning.config import from_dict, to_dict
from learning.errors import LearningError
from learning.template import TemplateConfig, edge_quads, make_template, uniform_laplacian

TOOL_LATENT = 512  # paper §3 / SoftRas Encoder dim_out: z_T in R^512
TASK_LATENT = 256  # appendix B: the last conv has 256 channels, z_G in R^256
TASK_IMAGE_SIZE = 128  # appendix A: 128 x 128 images; phi's 5 stride-2 convs + 4x4 conv need it
N_CAMERAS = 13  # dataset views: 12 tool views then the top-down view (models.cameras)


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
        if len(self.bound) != 3 or not all(b > 0 for b in self.bound):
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
    """

    NORMS = ("none", "group", "batch")

    same_convs: tuple[int, ...] = field(default=(0, 0, 0, 1, 1), metadata={
        "help": "phi: stride-1 convs before each of the five stride-2 convs (appendix B: 1 1 1 1 1)"})
    norm: str = field(default="none", metadata={
        "help": "phi: normalisation after every block conv: none (appendix B), group (GroupNorm, 8 groups) or batch",
        "choices": NORMS})

    def __post_init__(self) -> None:
        n = len(TaskEncoder.CHANNELS)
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
                f"decoder.latent ({self.decoder.latent}) must equal tool_encoder.latent ({self.tool_encoder.latent})"
            )
        if not self.sigma_ndc > 0:
            raise LearningError(f"ModelConfig.sigma_ndc must be positive [NDC^2], got {self.sigma_ndc!r}")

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


class ToolEncoder(nn.Module):
    """psi: (B, 4, S, S) RGB + silhouette in [0, 1] -> z_T (B, latent)."""

    def __init__(self, cfg: ToolEncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        c_in = 4
        for c in cfg.channels:  # SoftRas: 5x5 conv, stride 2, pad 2, BatchNorm, ReLU
            layers += [nn.Conv2d(c_in, c, 5, 2, 2), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            c_in = c
        side = cfg.image_size // 2 ** len(cfg.channels)
        layers.append(nn.Flatten())
        d_in = c_in * side * side
        for h in cfg.hidden:
            layers += [nn.Linear(d_in, h), nn.ReLU(inplace=True)]
            d_in = h
        layers.append(nn.Linear(d_in, cfg.latent))
        if cfg.relu_latent:
            layers.append(nn.ReLU(inplace=True))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        s = self.cfg.image_size
        if x.dim() != 4 or x.shape[1:] != (4, s, s):
            raise LearningError(f"ToolEncoder expects (B, 4, {s}, {s}) RGB + silhouette, got {tuple(x.shape)}")
        return self.net(x)


class MeshDecoder(nn.Module):
    """psi': z_T (B, latent) -> vertices (B, V, 3) [m] of the template deformed (faces fixed).

    NMR / SoftRas parametrisation: a vertex with template position b (normalised to the bound
    box, |b| < 1 per axis) and predicted offset o becomes sign(b) sigmoid(logit|b| + o), then
    is stretched towards the box faces around a learned centroid c in (-1, 1)^3, so every
    vertex stays in its template octant relative to c and inside ``bound``.
    """

    def __init__(self, cfg: MeshDecoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        vertices, faces = make_template(cfg.template)
        bound = np.asarray(cfg.bound)
        base = vertices / bound
        self.register_buffer("bound", torch.tensor(bound, dtype=torch.float32), persistent=False)
        self.register_buffer("base_sign", torch.tensor(np.sign(base), dtype=torch.float32), persistent=False)
        self.register_buffer("base_logit", torch.tensor(np.log(np.abs(base) / (1 - np.abs(base))), dtype=torch.float32),
                             persistent=False)
        self.register_buffer("template_vertices", torch.tensor(vertices, dtype=torch.float32), persistent=False)
        self.register_buffer("faces", torch.tensor(faces, dtype=torch.long), persistent=False)
        self.register_buffer("laplacian", torch.tensor(uniform_laplacian(faces, len(vertices)), dtype=torch.float32),
                             persistent=False)
        self.register_buffer("quads", torch.tensor(edge_quads(faces), dtype=torch.long), persistent=False)
        layers: list[nn.Module] = []
        d_in = cfg.latent
        for h in cfg.hidden:
            layers += [nn.Linear(d_in, h), nn.ReLU(inplace=True)]
            d_in = h
        self.mlp = nn.Sequential(*layers)
        self.fc_centroid = nn.Linear(d_in, 3)
        self.fc_bias = nn.Linear(d_in, 3 * len(vertices))

    @property
    def n_vertices(self) -> int:
        return int(self.template_vertices.shape[0])

    def forward(self, z: Tensor) -> Tensor:
        if z.dim() != 2 or z.shape[1] != self.cfg.latent:
            raise LearningError(f"MeshDecoder expects z_T of shape (B, {self.cfg.latent}), got {tuple(z.shape)}")
        h = self.mlp(z)
        centroid = torch.tanh(self.fc_centroid(h) * self.cfg.centroid_scale)[:, None, :]  # (B, 1, 3)
        bias = (self.fc_bias(h) * self.cfg.bias_scale).view(-1, self.n_vertices, 3)
        v = torch.sigmoid(self.base_logit + bias) * self.base_sign  # (B, V, 3) in (-1, 1)
        v = F.relu(v) * (1 - centroid) - F.relu(-v) * (1 + centroid) + centroid
        return v * self.bound


def _conv_elu(c_in: int, c_out: int, k: int, s: int, p: int, norm: str = "none") -> list[nn.Module]:
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, k, s, p)]
    if norm == "group":
        layers.append(nn.GroupNorm(8, c_out))
    elif norm == "batch":
        layers.append(nn.BatchNorm2d(c_out))
    return layers + [nn.ELU(inplace=True)]


class TaskEncoder(nn.Module):
    """phi (``TaskEncoderConfig``): five blocks of 5x5 convs, each ending in a stride-2 one, with
    16, 32, 64, 64, 128 channels, then a 4x4 conv (stride 1, pad 0) to 256; ELU after every conv.
    (B, 3, 128, 128) in [0, 1] -> z_G (B, 256)."""

    CHANNELS = (16, 32, 64, 64, 128)  # appendix B

    def __init__(self, cfg: TaskEncoderConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or TaskEncoderConfig()
        layers: list[nn.Module] = []
        c_in = 3
        for c, same in zip(self.CHANNELS, cfg.same_convs):
            for _ in range(same):
                layers += _conv_elu(c_in, c, 5, 1, 2, cfg.norm)
                c_in = c
            layers += _conv_elu(c_in, c, 5, 2, 2, cfg.norm)
            c_in = c
        layers += _conv_elu(c_in, TASK_LATENT, 4, 1, 0) + [nn.Flatten()]
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 4 or x.shape[1:] != (3, TASK_IMAGE_SIZE, TASK_IMAGE_SIZE):
            raise LearningError(f"TaskEncoder expects (B, 3, 128, 128) task images, got {tuple(x.shape)}")
        return self.net(x)


class Classifier(nn.Module):
    """sigma, appendix B: MLP 768 -> 1024 -> 512 -> 2 with ELU; h_cat (B, 768) -> logits (B, 2)."""

    def __init__(self, d_in: int = TASK_LATENT + TOOL_LATENT) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_in, 1024), nn.ELU(inplace=True), nn.Linear(1024, 512), nn.ELU(inplace=True),
                                 nn.Linear(512, 2))

    def forward(self, h: Tensor) -> Tensor:
        return self.net(h)


class ToolSynthModel(nn.Module):
    """psi, psi', phi and sigma, with the 13 dataset cameras for rendering decoded meshes."""

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        from learning.rasterizer import camera_tensors
        from models.cameras import tool_cameras, tool_topdown_camera

        self.cfg = cfg = cfg or ModelConfig()
        self.tool_encoder = ToolEncoder(cfg.tool_encoder)
        self.decoder = MeshDecoder(cfg.decoder)
        self.task_encoder = TaskEncoder(cfg.task_encoder)
        self.classifier = Classifier(TASK_LATENT + cfg.tool_encoder.latent)
        rot, lookat, extent = camera_tensors([*tool_cameras(), tool_topdown_camera()])
        self.register_buffer("cam_rotation", rot, persistent=False)  # (13, 3, 3)
        self.register_buffer("cam_lookat", lookat, persistent=False)  # (13, 3) [m]
        self.register_buffer("cam_extent", extent, persistent=False)  # (13,) [m]

    @property
    def faces(self) -> Tensor:
        """(F, 3) long, shared by every decoded mesh."""
        return self.decoder.faces

    def encode_tool(self, rgb: Tensor, silhouette: Tensor) -> Tensor:
        """psi: rgb (B, 3, S, S), silhouette (B, 1, S, S) in [0, 1] -> z_T (B, 512)."""
        return self.tool_encoder(torch.cat([rgb, silhouette], dim=1))

    def decode(self, z_tool: Tensor) -> tuple[Tensor, Tensor]:
        """psi': z_T (B, 512) -> vertices (B, V, 3) [m, tool frame], faces (F, 3)."""
        return self.decoder(z_tool), self.decoder.faces

    def encode_task(self, task_image: Tensor) -> Tensor:
        """phi: (B, 3, 128, 128) in [0, 1] -> z_G (B, 256)."""
        return self.task_encoder(task_image)

    def logits(self, z_task: Tensor, z_tool: Tensor) -> Tensor:
        """sigma([z_G, z_T]) -> (B, 2) logits; index 1 = feasible."""
        return self.classifier(torch.cat([z_task, z_tool], dim=1))

    def success_probability(self, z_task: Tensor, z_tool: Tensor) -> Tensor:
        """(B,) softmax probability that the tool solves the task."""
        return torch.softmax(self.logits(z_task, z_tool), dim=1)[:, 1]

    def silhouettes(self, vertices: Tensor, view_index: Tensor, size: int | None = None,
                    sigma: float | None = None) -> Tensor:
        """Soft silhouettes of decoded meshes.

        Args:
          vertices: (B, V, 3) [m].
          view_index: (B, K) long indices into the 13 cameras (0..11 tool views, 12 top-down).
          size: image size [px], default the encoder's view size.
          sigma: sharpness [px^2]; default ``cfg.sigma_ndc`` converted to pixels at ``size``.

        Returns:
          (B, K, size, size) in [0, 1].
        """
        from learning import rasterizer

        size = size or self.cfg.view_size
        if view_index.dim() != 2 or view_index.shape[0] != vertices.shape[0]:
            raise LearningError(f"view_index must be (B={vertices.shape[0]}, K), got {tuple(view_index.shape)}")
        if view_index.numel() and not (0 <= int(view_index.min()) and int(view_index.max()) < N_CAMERAS):
            raise LearningError(f"view_index must index the {N_CAMERAS} cameras (0..{N_CAMERAS - 1}), got {view_index.tolist()}")
        idx = view_index.to(self.cam_rotation.device)
        if sigma is None:
            sigma = rasterizer.sigma_from_ndc(self.cfg.sigma_ndc, size)
        return rasterizer.soft_silhouette(vertices, self.faces, self.cam_rotation[idx], self.cam_lookat[idx],
                                          self.cam_extent[idx], size, sigma)


def parameter_counts(model: ToolSynthModel) -> dict[str, int]:
    """Parameters per network and in total, frozen ones included (task-unaware freezes ψ and ψ'
    after reconstruction)."""
    parts = {"psi": model.tool_encoder, "psi_prime": model.decoder, "phi": model.task_encoder,
             "sigma": model.classifier}
    counts = {k: sum(p.numel() for p in m.parameters()) for k, m in parts.items()}
    counts["total"] = sum(counts.values())
    return counts
