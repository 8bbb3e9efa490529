"""Tool imagination: activation maximisation of σ's success in the tool latent space (paper §3.2, §4).

From the warm-start tool's z_T, step z_T down ∂L_task/∂z_T with the target ρ_s = 1 (success)
for up to S steps, stopping each instance on its own once σ(h_cat) ≥ γ. The paper writes the
update with a plus sign on the loss gradient; descending the loss towards success is what it
describes in words and what works, so that is what we do. The paper gives the step size
(0.01) but names no optimiser for this loop; its appendix B says all experiments use Adam, so
Adam is the default (``sgd``, z_T <- z_T - η ∂L/∂z_T, is kept). With plain SGD at 0.01 the
gradient of -log σ shrinks as σ nears 1 and σ ≥ γ = 0.997 is out of reach in 10,000 steps;
Adam's normalised steps reach it.

The random-walk baseline takes the same number of steps, each an isotropic Gaussian draw
scaled per dimension by the magnitude of the same gradient, η |∂L/∂z_T| ⊙ ε with ε ~ N(0, I),
and stops by the same rule. The paper (§4) gives "the absolute value of the ground-truth
gradient ... as the variance" of the draw, "to match the step size of our approach". We read
"variance" as the per-dimension scale (the standard deviation), since only then is a draw as
large as a gradient step η g: η |g|. That matches SGD's step, not Adam's, which moves about η
per dimension whatever |g| is: far more than η |g| where the gradient is small, as it is when
σ nears 1. So this walk slows down where σ is confident, and lingers there.
``random_walk_scale="matched"`` (an extension) scales each draw by the magnitude of the step
the configured optimiser would take from the same gradients instead.
Each step draws ε for every instance, stopped or not, so an instance's walk does not depend on
when the others stop.

Everything is batched over instances; ``logits_fn(z, idx)`` gets the still-active rows and
their instance indices (sorted), so the caller can pair them with each instance's task
embedding. A ``logits_fn`` that also has ``success_and_grad(z, idx)`` -> (σ_success, ∂L/∂z)
is stepped with that instead of autograd (``learning.latent.TaskBoundSigma``).

With ``verify`` (an extension, ``ImagineConfig.verify_every``), an instance also stops once the
2D check accepts the tool it has reached: every N steps the still active rows are decoded and
judged, so a tool that passes is kept, however unsure σ still is.

Two extensions keep z_T where training tools lie: ``LatentRegion`` clips it after every step;
``PrincipalCoordinates`` with ``imagine_in_coordinates`` steps the whitened principal
coordinates of the training latents instead of z_T itself.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from learning.errors import LearningError
from learning.imagine_config import ImagineConfig

log = logging.getLogger(__name__)
ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam defaults
LogitsFn = Callable[[Tensor, Tensor], Tensor]
#: ``verify(z, idx)``: whether the tool of each row of z (the instances idx) passes the 2D check.
Verify = Callable[[Tensor, Tensor], Sequence[bool]]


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
      verified: (B,) whether the instance stopped because ``verify`` accepted its tool; None when
        imagination ran without one.
    """

    z: Tensor
    prob: Tensor
    steps: Tensor
    reached: Tensor
    trajectory: Tensor
    snapshots: dict[int, Tensor] = field(default_factory=dict)
    verified: Tensor | None = None

    def stop_summary(self) -> dict[str, float]:
        """{"sigma_reached": share of instances whose σ reached the threshold, "median_steps": the
        median of the steps taken (the mean of the two middle values; torch's is the lower one)},
        and "verified", the share stopped by ``verify``, when it ran."""
        summary = {"sigma_reached": float(self.reached.double().mean()),
                   "median_steps": float(self.steps.double().quantile(0.5))}
        if self.verified is not None:
            summary["verified"] = float(self.verified.double().mean())
        return summary


def _loss_and_grad(logits_fn: LogitsFn, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
    """Per-instance success probability and ∂L/∂z of L = -log σ_success: from the function's own
    ``success_and_grad(z, idx)`` if it has one (a closed form), else by autograd."""
    closed = getattr(logits_fn, "success_and_grad", None)
    if closed is not None:
        return closed(z.detach(), idx)
    z = z.detach().requires_grad_(True)
    with torch.enable_grad():
        logits = logits_fn(z, idx)
        if logits.shape != (len(idx), 2):
            raise LearningError(f"logits_fn must return ({len(idx)}, 2) logits, got {tuple(logits.shape)}")
        target = torch.ones(len(idx), dtype=torch.long, device=z.device)
        loss = F.cross_entropy(logits, target, reduction="sum")  # sum: each row's gradient is its own
        (grad,) = torch.autograd.grad(loss, z)
    return torch.softmax(logits.detach(), dim=1)[:, 1], grad


class _Adam:
    """Adam on the rows of z, each row its own problem: moments per row, one shared step count
    (rows only ever leave the active set, so every active row has taken the same steps)."""

    def __init__(self, z: Tensor) -> None:
        self.m, self.v, self.t = torch.zeros_like(z), torch.zeros_like(z), 0

    def step(self, idx: Tensor, g: Tensor, lr: float) -> Tensor:
        (b1, b2), self.t = ADAM_BETAS, self.t + 1
        m = self.m[idx] = b1 * self.m[idx] + (1 - b1) * g
        v = self.v[idx] = b2 * self.v[idx] + (1 - b2) * g * g
        return -lr * (m / (1 - b1 ** self.t)) / ((v / (1 - b2 ** self.t)).sqrt() + ADAM_EPS)


def imagine(logits_fn: LogitsFn, z0: Tensor, cfg: ImagineConfig = ImagineConfig(),
            project: Callable[[Tensor], Tensor] | None = None, verify: Verify | None = None) -> ImagineResult:
    """Runs imagination (or the random walk) for every row of ``z0`` (B, D).

    ``project``, an extension the paper does not have, maps the stepped rows back into a region
    of the latent space after every step (``LatentRegion``), keeping z where the decoder and σ
    were trained, as Nguyen et al. (2016, "Synthesizing the preferred inputs for neurons in
    neural networks via deep generator networks") clip the code of their generator. ``verify`` is
    called every ``cfg.verify_every`` steps before the last (if that is > 0) on the active rows σ
    does not stop, and stops those whose tool it accepts.
    """
    if z0.dim() != 2 or not len(z0):
        raise LearningError(f"z0 must be (B, D) with B >= 1 instances, got {tuple(z0.shape)}")
    B = z0.shape[0]
    z = z0.detach().clone()
    steps = torch.full((B,), cfg.max_steps, dtype=torch.long)
    active = torch.ones(B, dtype=torch.bool)
    prob = torch.zeros(B, device=z.device, dtype=z.dtype)
    # one allocation up front: a small tensor kept from every step would land in the holes the
    # step's large temporaries leave, and fragment the heap by about one batch of z per step
    history = torch.zeros(cfg.max_steps + 1, B, dtype=z.dtype)
    snapshots: dict[int, Tensor] = {}
    walk = cfg.method == "random-walk"
    gen = torch.Generator(device=z.device).manual_seed(cfg.seed) if walk else None
    checking = verify is not None and cfg.verify_every > 0
    verified = torch.zeros(B, dtype=torch.bool)
    adam = _Adam(z) if cfg.optimizer == "adam" and (not walk or cfg.random_walk_scale == "matched") else None
    t0 = time.perf_counter()
    for step in range(cfg.max_steps + 1):
        idx = torch.nonzero(active).squeeze(1)
        full = len(idx) == B  # every row still active: no gathers and scatters
        rows = z if full else z[idx]
        p, g = _loss_and_grad(logits_fn, rows, idx.to(z.device))
        prob[idx] = p
        history[step] = prob.detach().cpu()
        if step in cfg.snapshots:
            snapshots[step] = z.detach().cpu().clone()
        done = (p >= cfg.threshold).cpu()
        if checking and step % cfg.verify_every == 0 and step < cfg.max_steps:
            ok = _check_rows(verify, rows, idx, ~done)
            verified[idx[ok]] = True
            done |= ok
        if done.any():
            steps[idx[done]] = step
            active[idx[done]] = False
        if step == cfg.max_steps or not active.any():
            break
        if step % 1000 == 0 and step:
            per_step = (time.perf_counter() - t0) / step
            log.info("%s step %d of %d: %d of %d instances still below γ (%.0f ms/step, at most %.1f min left)",
                     cfg.method, step, cfg.max_steps, int(active.sum()), B, 1e3 * per_step,
                     per_step * (cfg.max_steps - step) / 60)
        if done.any():
            keep = ~done
            idx, g, full = idx[keep], g[keep.to(g.device)], False
        # the gradient method's step; the random walk takes its magnitude (``gradient``: SGD's)
        delta = adam.step(idx, g, cfg.lr) if adam is not None else -cfg.lr * g
        if walk:
            eps = torch.randn(z.shape, generator=gen, device=z.device, dtype=z.dtype)  # every row, as said above
            delta = delta.abs() * (eps if full else eps[idx.to(z.device)])
        if full:
            z = z.add_(delta) if project is None else project(z + delta)
        else:
            z[idx] = z[idx] + delta if project is None else project(z[idx] + delta)
    snapshots[int(steps.max())] = z.detach().cpu().clone()
    return ImagineResult(z.detach(), prob.detach().cpu(), steps, ~active & ~verified, history[:step + 1].clone(),
                         snapshots, verified if checking else None)


def _check_rows(verify: Verify, rows: Tensor, idx: Tensor, which: Tensor) -> Tensor:
    """(len(idx),) bool: ``verify``'s verdict on the rows where ``which`` holds, False elsewhere."""
    ok = torch.zeros(len(idx), dtype=torch.bool)
    pick = torch.nonzero(which).squeeze(1)
    if len(pick):
        got = torch.as_tensor(list(verify(rows[pick.to(rows.device)], idx[pick])), dtype=torch.bool)
        if got.shape != (len(pick),):
            raise LearningError(f"verify must return one verdict per row: {len(pick)} rows, got {tuple(got.shape)}")
        ok[pick] = got
    return ok


def _check_fit(z: Tensor, variance: float, who: str) -> None:
    if z.dim() != 2 or len(z) < 2:
        raise LearningError(f"{who} needs (N >= 2, D) latents, got {tuple(z.shape)}")
    if not 0 < variance <= 1:
        raise LearningError(f"variance must be in (0, 1], got {variance}")


@torch.no_grad()
def principal_axes(z: Tensor, variance: float, who: str = "principal_axes") -> tuple[Tensor, Tensor, Tensor]:
    """(mean (D,), axes (D, k), standard deviations (k,)) of latents z (N, D): the fewest principal
    axes holding a share ``variance`` of their variance, never one without spread."""
    _check_fit(z, variance, who)
    mean = z.mean(0)
    _, sv, vt = torch.linalg.svd(z - mean, full_matrices=False)
    sd = sv / (len(z) - 1) ** 0.5
    share = torch.cumsum(sv ** 2, 0) / (sv ** 2).sum()
    k = int((share < variance - 1e-6).sum()) + 1  # the first axis whose cumulative share reaches it
    k = min(k, int((sd > sd[0] * 1e-6).sum()))
    if k == 0:  # every latent the same (a collapsed encoder): no axis to step along
        raise LearningError(f"{who}: the {len(z)} latents have no spread; a region needs latents that differ")
    return mean, vt[:k].T, sd[:k]


@dataclass(frozen=True)
class LatentRegion:
    """Where training latents z (N, D) lie: the per-dimension range of their coordinates in the
    principal axes that hold ``variance`` of their variance (1 = all D axes, the plain box of
    the coordinates). Calling it projects rows onto those axes and clips them to the range."""

    mean: Tensor
    axes: Tensor | None  # (D, k); None: all D coordinate axes (the plain box)
    low: Tensor
    high: Tensor

    @staticmethod
    @torch.no_grad()
    def fit(z: Tensor, variance: float = 1.0) -> LatentRegion:
        _check_fit(z, variance, "LatentRegion.fit")
        if variance == 1:
            return LatentRegion(torch.zeros_like(z[0]), None, z.min(0).values, z.max(0).values)
        mean, axes, _ = principal_axes(z, variance, "LatentRegion.fit")
        coords = (z - mean) @ axes
        return LatentRegion(mean, axes, coords.min(0).values, coords.max(0).values)

    @property
    def dims(self) -> int:
        return len(self.low)

    def __call__(self, z: Tensor) -> Tensor:
        if self.axes is None:
            return torch.clamp(z, self.low, self.high)
        coords = torch.clamp((z - self.mean) @ self.axes, self.low, self.high)
        return self.mean + coords @ self.axes.T


@dataclass(frozen=True)
class PrincipalCoordinates:
    """Whitened principal coordinates of training latents z (N, D), an extension: c = (z - μ) V / s
    over the k principal axes V holding ``variance`` of the variance, with s their standard
    deviations, and the range [low, high] that the training latents span in c.

    Training tool latents fill only a few directions of R^512 (99% of the variance of the shipped
    model's in 11). A step of Adam on z moves every one of the 512 coordinates by about η, most
    of them directions σ and ψ' never saw; a step on c moves along the training tools' own axes,
    each scaled to its spread (``imagine_in_coordinates``).
    """

    mean: Tensor
    basis: Tensor  # (D, k): V s, so z = μ + c basisᵀ
    inverse: Tensor  # (D, k): V / s, so c = (z - μ) inverse
    low: Tensor
    high: Tensor

    @staticmethod
    @torch.no_grad()
    def fit(z: Tensor, variance: float = 1.0) -> PrincipalCoordinates:
        mean, axes, sd = principal_axes(z, variance, "PrincipalCoordinates.fit")
        coords = (z - mean) @ (axes / sd)
        return PrincipalCoordinates(mean, axes * sd, axes / sd, coords.min(0).values, coords.max(0).values)

    @property
    def dims(self) -> int:
        return len(self.low)

    def state(self, prefix: str = "principal.") -> dict[str, Tensor]:
        """The tensors, for a checkpoint's ``extras``."""
        return {prefix + k: getattr(self, k) for k in ("mean", "basis", "inverse", "low", "high")}

    @staticmethod
    def from_state(extras: dict[str, Tensor], prefix: str = "principal.") -> PrincipalCoordinates | None:
        """The coordinates stored by ``state``, or None if ``extras`` holds none."""
        if prefix + "mean" not in extras:
            return None
        t = {k: extras[prefix + k].float() for k in ("mean", "basis", "inverse", "low", "high")}
        return PrincipalCoordinates(**t)

    def to(self, device) -> PrincipalCoordinates:
        return PrincipalCoordinates(*(t.to(device) for t in (self.mean, self.basis, self.inverse, self.low,
                                                              self.high)))

    def coords(self, z: Tensor) -> Tensor:
        """(B, k) coordinates of latents (B, D)."""
        return (z - self.mean) @ self.inverse

    def clip(self, c: Tensor) -> Tensor:
        return torch.clamp(c, self.low, self.high)


def imagine_in_coordinates(logits_fn: LogitsFn, z0: Tensor, cfg: ImagineConfig,
                           coords: PrincipalCoordinates, verify: Verify | None = None) -> ImagineResult:
    """``imagine`` on the principal coordinates c of z, clipped to the training range after every
    step. The part of each warm start off the k axes is kept as it is; results, and what ``verify``
    is given, are latents z."""
    c0 = coords.coords(z0)
    fn = _InCoordinates(logits_fn, coords, z0 - coords.mean - c0 @ coords.basis.T)
    check = None if verify is None else lambda c, idx: verify(fn.latent(c, idx), idx)
    res = imagine(fn, c0, cfg, coords.clip, check)
    every = torch.arange(len(z0))
    res.z = fn.latent(res.z, every).detach()
    res.snapshots = {s: fn.latent(c.to(z0.device), every).cpu() for s, c in res.snapshots.items()}
    return res


class _InCoordinates:
    """``logits_fn`` of z as a function of the coordinates c (B, k), z = μ + rest + c basisᵀ; with
    the closed-form gradient of ``logits_fn`` when it has one (∂L/∂c = ∂L/∂z basis)."""

    def __init__(self, logits_fn: LogitsFn, coords: PrincipalCoordinates, rest: Tensor) -> None:
        self.fn, self.coords, self.rest = logits_fn, coords, rest
        if hasattr(logits_fn, "success_and_grad"):
            self.success_and_grad = self._success_and_grad

    def latent(self, c: Tensor, idx: Tensor) -> Tensor:
        return self.coords.mean + self.rest[idx.to(self.rest.device)] + c @ self.coords.basis.T

    def __call__(self, c: Tensor, idx: Tensor) -> Tensor:
        return self.fn(self.latent(c, idx), idx)

    def _success_and_grad(self, c: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        p, g = self.fn.success_and_grad(self.latent(c, idx), idx)
        return p, g @ self.coords.basis
