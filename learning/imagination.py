"""Tool imagination: activation maximisation of σ's success in the tool latent space (paper §3.2, §4).

From the warm-start tool's z_T, repeat z_T <- z_T - η ∂L_task/∂z_T with the target ρ_s = 1
(success) for up to S steps, stopping each instance on its own once σ(h_cat) ≥ γ. The paper
writes the update with a plus sign on the loss gradient; descending the loss towards success
is what it describes in words and what works, so that is what we do.

The random-walk baseline takes the same number of steps, each an isotropic Gaussian draw
scaled per dimension by the magnitude of the same gradient, η |∂L/∂z_T| ⊙ ε with ε ~ N(0, I):
steps as large as the gradient method's, in random directions. It stops by the same rule.

Everything is batched over instances; ``logits_fn(z, idx)`` gets the still-active rows and
their instance indices, so the caller can pair them with each instance's task embedding.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from learning.errors import LearningError

log = logging.getLogger(__name__)
METHODS = ("gradient", "random-walk")
LogitsFn = Callable[[Tensor, Tensor], Tensor]


@dataclass(frozen=True)
class ImagineConfig:
    """Activation-maximisation settings.

    Attributes:
      method: ``gradient`` (the model's imagination) or ``random-walk`` (the baseline).
      lr: step size η (paper §4: 0.01).
      max_steps: step budget S (paper §4: 10,000).
      threshold: stop once σ's success probability reaches γ (paper §4: 0.997).
      snapshots: steps at which z_T is recorded for evolution figures (plus the final step).
      seed: seed of the random walk's draws.
    """

    method: str = "gradient"
    lr: float = 0.01
    max_steps: int = 10_000
    threshold: float = 0.997
    snapshots: tuple[int, ...] = (0, 10, 30, 100, 300, 1000, 3000, 10_000)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise LearningError(f"ImagineConfig.method must be one of {list(METHODS)}, got {self.method!r}")
        if not self.lr > 0:
            raise LearningError(f"ImagineConfig.lr must be positive, got {self.lr}")
        if self.max_steps < 0:
            raise LearningError(f"ImagineConfig.max_steps must be >= 0, got {self.max_steps}")
        if not 0 < self.threshold <= 1:
            raise LearningError(f"ImagineConfig.threshold must be in (0, 1], got {self.threshold}")


@dataclass
class ImagineResult:
    """Outcome for B instances.

    Attributes:
      z: (B, D) final latents.
      prob: (B,) final success probability.
      steps: (B,) steps taken (the stop step, or max_steps).
      reached: (B,) whether σ reached the threshold.
      trajectory: (T, B) success probability after each of the T = max steps taken + 1 steps
        (an instance's value stays fixed after it stops).
      snapshots: {step: (B, D)} latents at the configured steps that were reached, and the final.
    """

    z: Tensor
    prob: Tensor
    steps: Tensor
    reached: Tensor
    trajectory: Tensor
    snapshots: dict[int, Tensor] = field(default_factory=dict)


def _loss_and_grad(logits_fn: LogitsFn, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
    """Per-instance success probability and ∂L/∂z of L = -log σ_success."""
    z = z.detach().requires_grad_(True)
    with torch.enable_grad():
        logits = logits_fn(z, idx)
        if logits.shape != (len(idx), 2):
            raise LearningError(f"logits_fn must return ({len(idx)}, 2) logits, got {tuple(logits.shape)}")
        target = torch.ones(len(idx), dtype=torch.long, device=z.device)
        loss = F.cross_entropy(logits, target, reduction="sum")  # sum: each row's gradient is its own
        (grad,) = torch.autograd.grad(loss, z)
    return torch.softmax(logits.detach(), dim=1)[:, 1], grad


def random_walk_step(grad: Tensor, lr: float, generator: torch.Generator | None = None) -> Tensor:
    """η |g| ⊙ ε, ε ~ N(0, I): the baseline's step for gradient g (B, D)."""
    eps = torch.randn(grad.shape, generator=generator, device=grad.device, dtype=grad.dtype)
    return lr * grad.abs() * eps


def imagine(logits_fn: LogitsFn, z0: Tensor, cfg: ImagineConfig = ImagineConfig()) -> ImagineResult:
    """Runs imagination (or the random walk) for every row of ``z0`` (B, D)."""
    if z0.dim() != 2:
        raise LearningError(f"z0 must be (B, D), got {tuple(z0.shape)}")
    B = z0.shape[0]
    z = z0.detach().clone()
    steps = torch.full((B,), cfg.max_steps, dtype=torch.long)
    active = torch.ones(B, dtype=torch.bool)
    prob = torch.zeros(B, device=z.device)
    history = []
    snapshots: dict[int, Tensor] = {}
    gen = torch.Generator(device=z.device).manual_seed(cfg.seed) if cfg.method == "random-walk" else None
    for step in range(cfg.max_steps + 1):
        idx = torch.nonzero(active).squeeze(1)
        p, g = _loss_and_grad(logits_fn, z[idx], idx.to(z.device))
        prob[idx] = p
        history.append(prob.detach().cpu().clone())
        if step in cfg.snapshots:
            snapshots[step] = z.detach().cpu().clone()
        done = (p >= cfg.threshold).cpu()
        if done.any():
            steps[idx[done]] = step
            active[idx[done]] = False
        if step == cfg.max_steps or not active.any():
            break
        if step % 1000 == 0 and step:
            log.info("%s step %d: %d of %d instances still below γ", cfg.method, step, int(active.sum()), B)
        keep = ~done
        idx, g = idx[keep], g[keep.to(g.device)]
        if cfg.method == "gradient":
            z[idx] = z[idx] - cfg.lr * g
        else:
            z[idx] = z[idx] + random_walk_step(g, cfg.lr, gen)
    snapshots[int(steps.max())] = z.detach().cpu().clone()
    return ImagineResult(z.detach(), prob.detach().cpu(), steps, ~active | (prob.cpu() >= cfg.threshold),
                         torch.stack(history), snapshots)
