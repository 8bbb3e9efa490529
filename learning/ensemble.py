"""σ ensembles: imagination that must convince several σ at once, an extension the paper does not have.

Imagination climbs σ's success until σ ≥ γ, and a single σ is confidently wrong on some of the
latents it is led to (``learning.hardening``). Several σ that share one ψ, ψ' and φ (one
checkpoint's σ and σ hardened on from it, ``toolsynth harden``) misjudge in different places;
the loop follows whichever is least convinced of each instance (its success probability and
∂L/∂z_T) and stops only when every σ reaches γ, so a tool must fool all of them.

An ensemble file holds the extra σ only (fp16, about 2.6 MB each); ψ, ψ', φ and the first σ
stay in the checkpoint it was built from, matched on load by a digest of ψ, ψ' and φ, so the
file cannot be used with another checkpoint by mistake.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import torch
from torch import Tensor, nn

from learning.checkpoint import (
    ENSEMBLE_STAGE,
    Checkpoint,
    CheckpointError,
    code_version,
    load_checkpoint,
    load_variant,
    load_weights,
    save_checkpoint,
    weights_digest,
)
from learning.errors import LearningError

SIGMA = "classifier."  # state-dict prefix of σ; every other weight is ψ, ψ' or φ


def encoder_digest(model: nn.Module) -> str:
    """The digest of every weight but σ's (ψ, ψ', φ; ``weights_digest``): what an ensemble shares."""
    return weights_digest(model, skip=SIGMA)


def build_ensemble(checkpoint: str | os.PathLike, members: list[str | os.PathLike], out: str | os.PathLike) -> Path:
    """Writes the σ of ``members`` as an ensemble file for ``checkpoint``, whose own σ comes first.

    Raises:
      LearningError: no members, a member whose ψ, ψ' or φ differ from the checkpoint's, or a σ
        given twice (the ensemble follows its least convinced σ, so a second copy adds nothing and
        only makes the file claim one σ more than it holds).
    """
    if not members:
        raise LearningError("an ensemble needs at least one --members checkpoint besides --checkpoint")
    if Path(out).resolve() in {Path(p).resolve() for p in (checkpoint, *members)}:
        raise LearningError(f"--out {out} is one of its own inputs (--checkpoint or --members); give another file")
    base, ck = load_variant(checkpoint)
    digest = encoder_digest(base)
    seen = {weights_digest(base.classifier): checkpoint}
    weights, hardening = {}, []
    for i, path in enumerate(members, start=1):
        model, member = load_variant(path)
        hardening.append(member.config.get("hardening"))
        if encoder_digest(model) != digest:
            raise LearningError(f"{path}: its ψ, ψ' or φ differ from {checkpoint}'s; ensemble members must be σ "
                                f"hardened from that checkpoint (toolsynth harden), which leaves the rest unchanged")
        if (sigma := weights_digest(model.classifier)) in seen:
            raise LearningError(f"{path}: its σ is the one of {seen[sigma]}; every σ of an ensemble must differ "
                                "(--checkpoint's σ comes first, each of --members adds one)")
        seen[sigma] = path
        weights |= {f"member{i}.{k[len(SIGMA):]}": v for k, v in model.state_dict().items() if k.startswith(SIGMA)}
    config = {"ensemble": {"checkpoint": str(checkpoint), "members": [str(m) for m in members], "digest": digest,
                           "stage": ck.stage, "step": ck.step, "member_hardening": hardening}}
    ensemble = Checkpoint(ck.step, ENSEMBLE_STAGE, config, ck.model_config, ck.seed, ck.data_fingerprint,
                          code_version(), weights)
    return save_checkpoint(out, ensemble, half=True)


def load_sigmas(path: str | os.PathLike, model: nn.Module) -> list[nn.Module]:
    """σ of the ensemble file at ``path`` for ``model``: the model's own σ, then the file's.

    Raises:
      CheckpointError: the file is not an ensemble file, or was built for another checkpoint.
    """
    ck = load_checkpoint(path)
    if ck.stage != ENSEMBLE_STAGE:
        raise CheckpointError(f"{path}: a {ck.stage!r} checkpoint, not a σ ensemble (toolsynth ensemble writes those)")
    meta = ck.config["ensemble"]
    if meta["digest"] != encoder_digest(model):
        raise CheckpointError(f"{path} was built for {meta['checkpoint']} ({meta['stage']}, step {meta['step']}); "
                              f"its ψ, ψ' and φ are not this checkpoint's")
    sigmas = [model.classifier]
    for i in range(1, len(meta["members"]) + 1):
        sigma = copy.deepcopy(model.classifier)
        prefix = f"member{i}."
        load_weights(sigma, {k[len(prefix):]: v for k, v in ck.model.items() if k.startswith(prefix)},
                     f"{path} (σ member {i})")
        sigmas.append(sigma.requires_grad_(False).eval())
    return sigmas


class SigmaEnsemble:
    """Task-bound σ (``learning.latent.TaskBoundSigma``) combined: each instance follows the
    σ least convinced of it, so p ≥ γ means every σ is at γ."""

    def __init__(self, members: list) -> None:
        if not members:
            raise LearningError("SigmaEnsemble needs at least one σ")
        self.members = members

    def success_and_grad(self, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        """(p (B,), ∂L/∂z (B, D)) of the least convinced σ of every row."""
        out = [m.success_and_grad(z, idx) for m in self.members]
        if len(out) == 1:
            return out[0]
        p = torch.stack([o[0] for o in out])  # (K, B)
        k = p.argmin(0)
        rows = torch.arange(p.shape[1], device=p.device)
        return p[k, rows], torch.stack([o[1] for o in out])[k, rows]
