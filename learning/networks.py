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

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from learning.errors import LearningError
from learning.model_config import (
    N_CAMERAS,
    TASK_CHANNELS,
    TASK_IMAGE_SIZE,
    TASK_LATENT,
    TOOL_LATENT,
    MeshDecoderConfig,
    ModelConfig,
    TaskEncoderConfig,
    ToolEncoderConfig,
)
from learning.template import edge_quads, make_template, uniform_laplacian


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

    CHANNELS = TASK_CHANNELS

    def __init__(self, cfg: TaskEncoderConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or TaskEncoderConfig()
        layers: list[nn.Module] = []
        c_in = 3
        if cfg.coords:
            ramp = torch.linspace(-1.0, 1.0, TASK_IMAGE_SIZE)
            self.register_buffer("coords", torch.stack(torch.meshgrid(ramp, ramp, indexing="xy"))[None],
                                 persistent=False)  # (1, 2, H, W): x along the columns, y along the rows
            c_in += 2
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
        if self.cfg.coords:
            x = torch.cat([x, self.coords.expand(len(x), -1, -1, -1)], 1)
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
