"""Imagination's latent space: σ bound to a task, the region imagination steps in, and encoding
and decoding (instances of a split, or images), shared by ``toolsynth eval`` (``learning.experiments``),
``toolsynth harden``, ``toolsynth imagine`` and the demo.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import DataLoader, Subset

from learning.checkpoint import Checkpoint
from learning.data import evenly_spaced
from learning.errors import LearningError
from learning.imagination import (
    ImagineConfig,
    ImagineResult,
    LatentRegion,
    PrincipalCoordinates,
    Verify,
    imagine,
    imagine_in_coordinates,
)
from learning.imagine_config import check_verify_margin
from sim.specs import TaskSpec

REGION_ITEMS = 2_000  # training items whose tool latents define the latent region


def stored_imagination(ckpt: Checkpoint) -> tuple[PrincipalCoordinates | None, float]:
    """(principal coordinates, step size) that a hardened checkpoint's σ was hardened for
    (``learning.hardening``), so it imagines without the dataset; (None, the paper's 0.01) for any
    other checkpoint. Only principal coordinates are stored: a σ hardened on z_T with a clipping
    box (``--latent-space z --latent-region v``) gets its step size here, not its box."""
    coords = PrincipalCoordinates.from_state(ckpt.extras)
    hardening = ckpt.config.get("hardening")
    return coords, float(hardening["imagine_lr"]) if hardening else ImagineConfig.lr


class TaskBoundSigma:
    """σ's logits as a function of z_T alone, the task's share of the first layer computed once.

    h_cat = [z_G, z_T] enters a Linear layer, so W h_cat + b = W_G z_G + b + W_T z_T. Called as
    ``fn(z, idx)`` it gives differentiable logits. ``success_and_grad`` gives σ's success
    probability p and ∂L/∂z_T of L = -log p in closed form for appendix B's MLP (Linear, ELU,
    Linear, ELU, Linear), which ``imagine`` uses in place of autograd: the same four matrix
    products, with the elementwise work done in place (on the 2 CPU cores, 77 against 81 ms
    per random-walk step of 1,250 instances, of which the products take 62).
    """

    def __init__(self, sigma: nn.Module, z_task: Tensor) -> None:
        net = sigma.net
        kinds = [type(m).__name__ for m in net]
        if kinds != ["Linear", "ELU", "Linear", "ELU", "Linear"]:
            raise LearningError(f"σ must be appendix B's Linear-ELU-Linear-ELU-Linear MLP, got {'-'.join(kinds)}")
        if any(m.alpha != 1 for m in net[1::2]):
            raise LearningError(f"σ's ELUs must have alpha = 1 (the closed-form gradient assumes it), got "
                                f"{[m.alpha for m in net[1::2]]}")
        first, d_task = net[0], z_task.shape[1]
        self.const = (z_task @ first.weight[:, :d_task].T + first.bias).detach()  # (N, H1)
        self.w_tool = first.weight[:, d_task:].detach()  # (H1, D)
        self._every = torch.arange(len(z_task), device=z_task.device)
        self.rest = net[1:]
        self.w2, self.b2 = net[2].weight.detach(), net[2].bias.detach()
        w3, b3 = net[4].weight.detach(), net[4].bias.detach()
        self.w3 = w3[1] - w3[0]  # success minus failure logit, (H2,)
        self.b3 = b3[1] - b3[0]

    def _const(self, idx: Tensor) -> Tensor:
        every = len(idx) == len(self.const) and torch.equal(idx, self._every)
        return self.const if every else self.const[idx]  # no copy while every instance is active

    def __call__(self, z: Tensor, idx: Tensor) -> Tensor:
        return self.rest(z @ self.w_tool.T + self._const(idx))

    @torch.no_grad()
    def success_and_grad(self, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        """(p (B,), ∂L/∂z (B, D)) for L = -log p, summed over rows (each row's gradient is its own).

        With d = logit_success - logit_failure, p = sigmoid(d) and ∂L/∂d = p - 1; an ELU's
        derivative is min(h + 1, 1) of its output h (exp(a) below 0, 1 above).
        """
        h1 = F.elu_(torch.addmm(self._const(idx), z, self.w_tool.T))
        h2 = F.elu_(torch.addmm(self.b2, h1, self.w2.T))
        p = torch.sigmoid(h2 @ self.w3 + self.b3)
        g = h2.add_(1).clamp_(max=1).mul_(self.w3).mul_((p - 1)[:, None])  # ∂L/∂a2
        g = torch.mm(g, self.w2).mul_(h1.add_(1).clamp_(max=1))  # ∂L/∂a1
        return p, g @ self.w_tool


def task_bound_logits(model, z_task: Tensor, sigmas: list[nn.Module] | None = None):
    """σ of ``model`` bound to the task latents ``z_task`` (N, 256), see ``TaskBoundSigma``; with
    ``sigmas`` (``learning.ensemble.load_sigmas``), their ``SigmaEnsemble`` instead."""
    from learning.ensemble import SigmaEnsemble

    if sigmas is None:
        return TaskBoundSigma(model.classifier, z_task)
    return SigmaEnsemble([TaskBoundSigma(s, z_task) for s in sigmas])


Region = LatentRegion | PrincipalCoordinates | None


def fit_region(model, data: Path, variance: float, space: str, device, seed: int = 0) -> Region:
    """The latent region of ``EvalConfig.latent_region`` / ``latent_space`` for a model, fitted to the
    latents of ``REGION_ITEMS`` evenly spaced training tools (None when ``variance`` is 0)."""
    from sim.dataset.torch_data import ToolTaskDataset

    if not variance:
        return None
    train = ToolTaskDataset(Path(data) / "train", tool_size=model.cfg.view_size, seed=seed)
    # evenly spaced, not stratified (learning.data.stratified): over the split's type x label order
    # some groups get half the items of others. Kept so, as the shipped hardened σ and every
    # committed evaluation in principal coordinates were made with this region.
    z_train, _ = encode_instances(model, Subset(train, evenly_spaced(len(train), REGION_ITEMS)), device, tasks=False)
    return (PrincipalCoordinates.fit if space == "principal" else LatentRegion.fit)(z_train, variance)


def imagine_in_region(logits_fn, z0: Tensor, cfg: ImagineConfig, region: Region,
                      verify: Verify | None = None) -> ImagineResult:
    """Imagination on z_T (clipped to a ``LatentRegion``, if any) or on ``PrincipalCoordinates``;
    ``verify`` (``DecodedCheck``) stops an instance whose tool passes, see ``ImagineConfig.verify_every``."""
    if isinstance(region, PrincipalCoordinates):
        return imagine_in_coordinates(logits_fn, z0, cfg, region, verify)
    return imagine(logits_fn, z0, cfg, region, verify)


class DecodedCheck:
    """``verify`` of ``learning.imagination.imagine``: each row's latent decoded by ψ' and judged on
    its instance's task by the 2D check (``learning.judge.judge_meshes``, over ``executor``'s
    workers if given), as the imagined tool is judged at the end; with ``margin`` [m], on the
    task with every obstacle grown by that much (``TaskSpec.grown``), so a tool it accepts has a
    pose that clears them by that much."""

    def __init__(self, model, tasks: Sequence[TaskSpec], executor: Executor | None = None,
                 margin: float = 0.0) -> None:
        self.model, self.tasks, self.executor = model, [t.grown(margin) for t in tasks], executor
        self.faces = model.faces.cpu().numpy()
        self.template = model.decoder.template_vertices.cpu().numpy()

    def __call__(self, z: Tensor, idx: Tensor) -> list[bool]:
        from learning.judge import judge_meshes

        tasks = [self.tasks[i] for i in idx.tolist()]
        verts = decode(self.model, z.to(self.model.faces.device))
        return [v.feasible for v, _ in judge_meshes(tasks, verts, self.faces, self.template, self.executor)]


@torch.no_grad()
def encode_instances(model, dataset, device, batch_size: int = 64, tasks: bool = True) -> tuple[Tensor, Tensor | None]:
    """(z_T of each instance's input view, z_G of its task, or None without ``tasks``)."""
    zt, zg = [], []
    for b in DataLoader(dataset, batch_size=batch_size):
        zt.append(model.encode_tool(b["view_rgb"][:, 0].to(device), b["view_sil"][:, 0].to(device)))
        if tasks:
            zg.append(model.encode_task(b["task_image"].to(device)))
    return torch.cat(zt), torch.cat(zg) if tasks else None


@torch.no_grad()
def decode(model, z: Tensor, batch_size: int = 256) -> np.ndarray:
    """(B, V, 3) vertices [m] of decoded latents."""
    out = [model.decode(z[i:i + batch_size])[0].cpu().numpy() for i in range(0, len(z), batch_size)]
    return np.concatenate(out)


@dataclass(frozen=True)
class ImaginedFromImages:
    """``imagine_from_images``'s outcome for B instances.

    Attributes:
      result: the imagination run (σ, steps, snapshots).
      config: the settings it ran with.
      start, final: (B, V, 3) vertices [m] of the decoded warm starts and imagined tools.
      faces, template: the decoder's faces and template vertices (for ``judge_mesh``).
      space: ``z_T`` or ``principal coordinates`` (a hardened checkpoint's stored region).
      sigmas: how many σ imagination had to convince.
    """

    result: ImagineResult
    config: ImagineConfig
    start: np.ndarray
    final: np.ndarray
    faces: np.ndarray
    template: np.ndarray
    space: str
    sigmas: int


def imagine_from_images(model, ck, rgb: np.ndarray, sil: np.ndarray, task_images: np.ndarray,
                        sigmas: list[nn.Module] | None = None, tasks: Sequence[TaskSpec] | None = None,
                        verify_margin: float = 0.0, **settings) -> ImaginedFromImages:
    """Imagines a tool for each (tool view, task image) pair, as ``toolsynth imagine`` and the demo do.

    ``rgb`` (B, H, W, 3) uint8 views, ``sil`` (B, H, W) their silhouettes, ``task_images`` (B, 128,
    128, 3) uint8. A hardened checkpoint (``ck``) steps the principal coordinates and the step size
    it was hardened with (``stored_imagination``); ``sigmas``, the σ of an ensemble file
    (``learning.ensemble.load_sigmas``), must all be convinced; ``settings`` override
    ``ImagineConfig`` fields. With ``verify_every`` among them, the 2D check judges the tools on
    ``tasks`` (one per pair) on the way, their obstacles grown by ``verify_margin`` [m]
    (``DecodedCheck``).
    """
    from sim.dataset.torch_data import task_tensor, tool_tensors

    device = model.faces.device
    region, lr = stored_imagination(ck)
    if region is not None:
        region = region.to(device)
    rgb_t, sil_t = tool_tensors(rgb, sil, model.cfg.view_size)
    with torch.no_grad():
        z0 = model.encode_tool(rgb_t.to(device), sil_t.to(device))
        zg = model.encode_task(task_tensor(task_images).to(device))
    settings = {"lr": lr} | {k: v for k, v in settings.items() if v is not None}
    cfg = ImagineConfig(**settings)
    check_verify_margin(verify_margin, cfg.verify_every)
    if cfg.verify_every and (tasks is None or len(tasks) != len(z0)):
        raise LearningError(f"verify_every needs one task per pair to judge the tools on: {len(z0)} pairs, "
                            f"{'no' if tasks is None else len(tasks)} tasks")
    verify = DecodedCheck(model, tasks, margin=verify_margin) if cfg.verify_every else None
    res = imagine_in_region(task_bound_logits(model, zg, sigmas), z0, cfg, region, verify)
    return ImaginedFromImages(res, cfg, decode(model, z0), decode(model, res.z.to(device)), model.faces.cpu().numpy(),
                              model.decoder.template_vertices.cpu().numpy(),
                              "z_T" if region is None else "principal coordinates",
                              1 if sigmas is None else len(sigmas))
