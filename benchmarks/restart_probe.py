"""Would restarts rescue imagination where σ never reaches γ? As JSON, on val only.

    python benchmarks/restart_probe.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        --sigmas assets/checkpoints/task-driven-hardened-sigmas.pt --data data --types E \
        --out docs/benchmarks/restart_probe.json

Almost every failure of the task-driven σ ensemble on val E is an instance whose least convinced
σ never reaches γ in the 10,000 steps (``docs/benchmarks/failure_anatomy.json``), while an
ensemble that does reach γ is nearly always right. So imagine each infeasible val item of
``--types`` from its warm start (the checkpoint's stored settings, as ``toolsynth imagine``);
for every instance below γ, imagine again from ``--restarts`` copies of the warm start moved by
Gaussian noise of ``--noise`` standard deviations along the whitened principal coordinates,
``--restart-steps`` steps each. Reported: how often a restart reaches γ, how often any run of an
instance gives a feasible tool (what an oracle could pick), and the success when the run σ
scores highest is kept (what imagination itself could pick).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import Subset

from learning.checkpoint import load_variant, write_json
from learning.ensemble import load_sigmas
from learning.experiments import imagination_instances
from learning.imagination import ImagineConfig, PrincipalCoordinates
from learning.judge import judge_meshes
from learning.latent import decode, encode_instances, imagine_in_region, stored_imagination, task_bound_logits
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES
from toolsynth.cliutil import command_line


class ValInstances(NamedTuple):
    """A hardened checkpoint's model with its stored imagination settings (principal coordinates,
    step size) and σ ensemble, and the infeasible val items of some types it would imagine."""

    model: torch.nn.Module
    region: PrincipalCoordinates
    lr: float
    members: list | None
    idx: list[int]
    z0: torch.Tensor
    zg: torch.Tensor
    tasks: list


def add_val_arguments(p: argparse.ArgumentParser, types: str) -> None:
    """The flags of ``val_instances``: --checkpoint, --sigmas, --data and --types (default ``types``)."""
    p.add_argument("--checkpoint", type=Path, required=True, help="a hardened task-driven checkpoint")
    p.add_argument("--sigmas", type=Path, default=None, help="its σ ensemble file (toolsynth ensemble)")
    p.add_argument("--data", type=Path, required=True, help="dataset root (its val split is used)")
    p.add_argument("--types", default=types, help="scenario types whose infeasible val items are imagined")


def val_instances(checkpoint: Path, sigmas: Path | None, data: Path, types: str) -> ValInstances:
    """The infeasible val items of ``types`` among the 250 ``toolsynth eval --imagination-split val
    --n 250`` takes, encoded by ``checkpoint`` (a hardened one) as eval encodes them."""
    model, ck = load_variant(checkpoint)
    region, lr = stored_imagination(ck)
    if region is None:
        raise SystemExit(f"{checkpoint}: no stored principal coordinates; give a hardened checkpoint")
    members = load_sigmas(sigmas, model) if sigmas else None
    with SplitReader(data / "val") as reader:
        idx = [i for i in imagination_instances(reader, 250) if SCENARIO_TYPES[int(reader.scenario[i])] in types]
        with torch.no_grad():  # each item's input view and task, as toolsynth eval encodes them
            z0, zg = encode_instances(model, Subset(ToolTaskDataset(reader), idx), "cpu")
        tasks = [reader.task(i) for i in idx]
    return ValInstances(model, region, lr, members, idx, z0, zg, tasks)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_val_arguments(p, types="E")
    p.add_argument("--restarts", type=int, default=6)
    p.add_argument("--noise", type=float, default=0.5, help="restart noise [whitened standard deviations]")
    p.add_argument("--restart-steps", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    model, region, lr, members, idx, z0, zg, tasks = val_instances(args.checkpoint, args.sigmas, args.data, args.types)
    faces, template = model.faces.numpy(), model.decoder.template_vertices.numpy()

    def run(zg, z0, tasks, max_steps):
        cfg = ImagineConfig(lr=lr, max_steps=max_steps, snapshots=())
        res = imagine_in_region(task_bound_logits(model, zg, members), z0, cfg, region)
        ok = np.array([v.feasible for v, _ in judge_meshes(tasks, decode(model, res.z), faces, template)])
        return ok, res.prob.numpy(), res.reached.numpy()

    ok, prob, reached = run(zg, z0, tasks, ImagineConfig.max_steps)
    below = np.nonzero(~reached)[0]
    K = args.restarts
    noise = torch.randn(len(below) * K, region.dims, generator=torch.Generator().manual_seed(args.seed))
    starts = z0[below].repeat_interleave(K, 0) + (args.noise * noise) @ region.basis.T
    if len(below):
        ok_r, prob_r, reached_r = (a.reshape(len(below), K) for a in run(
            zg[below].repeat_interleave(K, 0), starts, [tasks[j] for j in below for _ in range(K)], args.restart_steps))
    else:  # every instance reached γ
        ok_r = reached_r = np.zeros((0, K), dtype=bool)
        prob_r = np.zeros((0, K))
    runs_ok = np.concatenate([ok[below, None], ok_r], 1)  # the first run, then the restarts
    runs_p = np.concatenate([prob[below, None], prob_r], 1)
    picked = ok.copy()
    picked[below] = runs_ok[np.arange(len(below)), runs_p.argmax(1)]
    any_ok = ok.copy()
    any_ok[below] = runs_ok.any(1)
    pct = lambda x: round(100 * float(np.mean(x)), 1) if np.size(x) else None
    result = {
        "command": command_line(), "machine": platform.machine(), "threads": args.threads,
        "torch": torch.__version__, "checkpoint": str(args.checkpoint), "sigmas": str(args.sigmas),
        "types": args.types, "n": len(idx), "restarts": K, "noise": args.noise, "restart_steps": args.restart_steps,
        "first_run": {"success": pct(ok), "reached": pct(reached), "success_when_reached": pct(ok[reached])},
        "below_gamma": {"n": len(below), "success_of_the_first_run": pct(ok[below]),
                        "a_restart_reaches_gamma": pct(reached_r.any(1)),
                        "success_of_restarts": pct(ok_r), "success_when_a_restart_reaches_gamma": pct(ok_r[reached_r])},
        "success": {"first run": pct(ok), "the run sigma scores highest": pct(picked),
                    "any run (an oracle's pick)": pct(any_ok)},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(result, flush=True)
    write_json(args.out, result)


if __name__ == "__main__":
    main()
