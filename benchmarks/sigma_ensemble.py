"""Imagination against several σ at once, on val, as JSON: does a tool that must convince every
σ of an ensemble fool the 2D check less often than one that convinces a single σ?

    python benchmarks/sigma_ensemble.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        runs/harden2-td/round4.pt runs/harden2-td/round8.pt --combine min \
        --out docs/results/imagination-val/ensemble/min.json

Every checkpoint must share ψ, ψ' and φ with the first (σ hardened from it, ``toolsynth harden``),
so z_T means the same to all of them. ``min`` follows the least convinced σ of each instance
(its success probability, its gradient) and stops when all reach γ; ``mean`` takes the
geometric mean of the probabilities (the mean of the losses -log p). The loop is
``toolsynth eval``'s with ``--latent-space principal --latent-region 1 --lr 0.1`` on the same
val instances as ``docs/results/imagination-val/`` (the first 50 infeasible items of each type),
judged by the same 2D check. One checkpoint given twice reproduces that single σ's row.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch import Tensor
from torch.utils.data import Subset

from learning.checkpoint import load_model
from learning.errors import LearningError
from learning.experiments import (
    decode,
    encode_instances,
    fit_region,
    imagination_instances,
    imagine_in_region,
    judge_all,
    task_bound_logits,
)
from learning.imagination import ImagineConfig
from learning.stats import rates_by_type
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES

COMBINE = ("min", "mean")


class SigmaEnsemble:
    """Success probability and ∂L/∂z of several task-bound σ (``TaskBoundSigma``) combined."""

    def __init__(self, members: list, combine: str) -> None:
        if combine not in COMBINE:
            raise LearningError(f"combine must be one of {list(COMBINE)}, got {combine!r}")
        self.members, self.combine = members, combine

    def success_and_grad(self, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        out = [m.success_and_grad(z, idx) for m in self.members]
        p, g = torch.stack([o[0] for o in out]), torch.stack([o[1] for o in out])  # (K, B), (K, B, D)
        if self.combine == "min":
            k, rows = p.argmin(0), torch.arange(p.shape[1], device=p.device)
            return p[k, rows], g[k, rows]
        return p.clamp_min(1e-30).log().mean(0).exp(), g.mean(0)


def shared_encoders(models: list, paths: list[str]) -> None:
    """Raises unless every model has the first one's ψ, ψ' and φ (only σ may differ)."""
    first = models[0].state_dict()
    for model, path in zip(models[1:], paths[1:]):
        for k, v in model.state_dict().items():
            if not k.startswith("classifier.") and not torch.equal(v, first[k]):
                raise LearningError(f"{path}: {k} differs from {paths[0]}'s; the ensemble needs one ψ, ψ' and φ")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", nargs="+", required=True, help="σ of the ensemble; the first gives ψ, ψ' and φ")
    p.add_argument("--combine", choices=COMBINE, default="min")
    p.add_argument("--data", type=Path, default=Path("data"), help="dataset root (val and train splits)")
    p.add_argument("--n", type=int, default=250, help="val instances, spread evenly over the types")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    device = torch.device("cpu")
    models = [load_model(c, device)[0].requires_grad_(False) for c in a.checkpoint]
    shared_encoders(models, a.checkpoint)
    base = models[0]
    val = SplitReader(a.data / "val")
    idx = imagination_instances(val, a.n)
    types = [SCENARIO_TYPES[int(val.scenario[i])] for i in idx]
    z0, zg = encode_instances(base, Subset(ToolTaskDataset(val, seed=0), idx), device)
    region = fit_region(base, a.data, 1.0, "principal", device)
    ensemble = SigmaEnsemble([task_bound_logits(m, zg) for m in models], a.combine)
    t0 = time.perf_counter()
    res = imagine_in_region(ensemble, z0, ImagineConfig("gradient", 0.1, 10_000, 0.997), region)
    seconds = time.perf_counter() - t0
    verdicts = judge_all(val, idx, decode(base, res.z), base.faces.cpu().numpy(),
                         base.decoder.template_vertices.cpu().numpy())
    rates = rates_by_type([v.feasible for v, _ in verdicts], types)
    out = {"checkpoints": a.checkpoint, "combine": a.combine, "n": len(idx), "imagine_seconds": seconds,
           "threads": torch.get_num_threads(), "sigma_reached": float(res.reached.float().mean()),
           "median_steps": float(res.steps.float().median()), "imagination": {k: v.to_dict() for k, v in rates.items()}}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: round(v.mean * 100, 1) for k, v in rates.items()}))


if __name__ == "__main__":
    main()
