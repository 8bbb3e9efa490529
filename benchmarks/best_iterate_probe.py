"""Would keeping σ's best iterate rescue imagination where σ never reaches γ? As JSON, on val only.

    python benchmarks/best_iterate_probe.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        --sigmas assets/checkpoints/task-driven-hardened-sigmas.pt --data data --types BE \
        --out docs/benchmarks/best_iterate_probe.json

Imagination returns the latent it stops at: the first to reach γ, or the last of its 10,000
steps. Where σ never reaches γ (nearly every failure on B and E, ``failure_anatomy.json``), the
latent σ scored highest on the way might be the better tool. This imagines each infeasible val
item of ``--types`` (of the 250 ``toolsynth eval --imagination-split val --n 250`` takes) with the
checkpoint's stored settings, records the latent every ``--every`` steps, and judges with the 2D
check both the final latent and, for the instances below γ, the recorded latent with the highest
success probability (of the least convinced σ, with ``--sigmas``).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch
from restart_probe import add_val_arguments, val_instances

from learning.checkpoint import write_json
from learning.imagination import ImagineConfig
from learning.judge import judge_meshes
from learning.latent import decode, imagine_in_region, task_bound_logits
from toolsynth.cliutil import command_line


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_val_arguments(p, types="BE")
    p.add_argument("--every", type=int, default=100, help="steps between recorded latents")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    model, region, lr, members, idx, z0, zg, tasks = val_instances(args.checkpoint, args.sigmas, args.data, args.types)
    faces, template = model.faces.numpy(), model.decoder.template_vertices.numpy()
    cfg = ImagineConfig(lr=lr, snapshots=tuple(range(0, ImagineConfig.max_steps + 1, args.every)))
    sigma = task_bound_logits(model, zg, members)
    res = imagine_in_region(sigma, z0, cfg, region)
    every = torch.arange(len(idx))
    recorded = sorted(s for s in res.snapshots if s in cfg.snapshots)
    prob = np.stack([sigma.success_and_grad(res.snapshots[s], every)[0].numpy() for s in recorded], 1)  # (B, S)
    prob[np.array(recorded)[None, :] > res.steps.numpy()[:, None]] = -1  # not reached before the stop
    best = prob.argmax(1)
    reached = res.reached.numpy()
    z_best = torch.stack([res.snapshots[recorded[b]][k] for k, b in enumerate(best)])
    z_kept = torch.where(torch.as_tensor(reached)[:, None], res.z, z_best)
    judge = lambda z: np.array([v.feasible for v, _ in judge_meshes(tasks, decode(model, z), faces, template)])
    ok_final, ok_best = judge(res.z), judge(z_kept)
    types = np.array([t.scenario for t in tasks])
    below = ~reached
    result = {
        "command": command_line(), "machine": platform.machine(), "threads": args.threads, "torch": torch.__version__,
        "checkpoint": str(args.checkpoint), "sigmas": str(args.sigmas), "every": args.every, "n": len(idx),
        "reached_gamma": round(float(reached.mean()), 3),
        "below_gamma": {"n": int(below.sum()),
                        "final_sigma_mean": round(float(res.prob.numpy()[below].mean()), 4) if below.any() else None,
                        "best_sigma_mean": round(float(prob[np.arange(len(idx)), best][below].mean()), 4)
                        if below.any() else None,
                        "best_step_median": float(np.median(np.array(recorded)[best][below])) if below.any() else None},
        "successes": {t: {"n": int((types == t).sum()), "final": int(ok_final[types == t].sum()),
                          "best_iterate": int(ok_best[types == t].sum()),
                          "differ": int((ok_final != ok_best)[types == t].sum())} for t in sorted(set(types))},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(result, flush=True)
    write_json(args.out, result)


if __name__ == "__main__":
    main()
