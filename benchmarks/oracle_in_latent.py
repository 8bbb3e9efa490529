"""Does the latent space hold the tools imagination should find, and does σ accept them? As JSON.

    python benchmarks/oracle_in_latent.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        --sigmas assets/checkpoints/task-driven-hardened-sigmas.pt --out docs/benchmarks/oracle_in_latent.json

For the first ``--per-type`` val imagination instances of each type (``toolsynth eval
--imagination-split val``'s), the first ``--tools`` feasible candidates of the oracle's grid
(``learning.oracle.candidates``, most capable first) are rendered in tool view 0, encoded by ψ
and decoded by ψ'. Reported per type: the share of decoded meshes the 2D check accepts on
their task (can z_T represent a solution?), and the share σ scores at γ = 0.997 or more, alone
and as the ensemble of ``--sigmas`` (would imagination stop there?), with σ's median.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from learning.checkpoint import load_model
from learning.ensemble import load_sigmas
from learning.experiments import imagination_instances
from learning.judge import judge_mesh
from learning.latent import decode, task_bound_logits
from learning.oracle import candidates
from models.tools import footprint, tool_mesh
from sim.dataset.reader import SplitReader
from sim.dataset.store import write_json
from sim.dataset.torch_data import task_tensor, tool_tensors
from sim.feasibility import check
from sim.render import render_tool_views
from sim.specs import SCENARIO_TYPES

GAMMA = 0.997  # paper §4


@torch.no_grad()
def encode_tool(model, tool) -> torch.Tensor:
    rgb, sil = render_tool_views(tool_mesh(tool), tool.texture)
    return model.encode_tool(*tool_tensors(rgb[:1], sil[:1], model.cfg.view_size))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--sigmas", type=Path, required=True, help="σ ensemble file for the checkpoint")
    p.add_argument("--data", type=Path, default=Path("data"), help="dataset root (its val split)")
    p.add_argument("--per-type", type=int, default=25)
    p.add_argument("--tools", type=int, default=4, help="feasible oracle candidates per task")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    model, _ = load_model(a.checkpoint)
    model.requires_grad_(False)
    sigmas = load_sigmas(a.sigmas, model)
    val = SplitReader(a.data / "val")
    faces, template = model.faces.numpy(), model.decoder.template_vertices.numpy()
    instances = imagination_instances(val, 0)
    latents: dict = {}
    out: dict = {"checkpoint": str(a.checkpoint), "sigmas": str(a.sigmas), "per_type": a.per_type,
                 "tools": a.tools, "types": {}}
    for name in SCENARIO_TYPES:
        idx = [i for i in instances if SCENARIO_TYPES[int(val.scenario[i])] == name][:a.per_type]
        rows = []
        for i in tqdm(idx, desc=name):
            task = val.task(i)
            tools = [t for t in candidates() if check(task, footprint(t)).feasible][:a.tools]
            for t in tools:
                if t not in latents:
                    latents[t] = encode_tool(model, t)
            z = torch.cat([latents[t] for t in tools])
            with torch.no_grad():
                zg = model.encode_task(task_tensor(val.task_image(i)[None])).expand(len(z), -1)
            every = torch.arange(len(z))
            alone = task_bound_logits(model, zg).success_and_grad(z, every)[0]
            ensemble = task_bound_logits(model, zg, sigmas).success_and_grad(z, every)[0]
            feasible = [judge_mesh(task, v, faces, template)[0].feasible for v in decode(model, z)]
            rows += list(zip(feasible, alone.tolist(), ensemble.tolist()))
        r = np.array(rows, dtype=float)
        out["types"][name] = {"tasks": len(idx), "tools": len(r), "decoded_feasible": float(r[:, 0].mean()),
                              "sigma_at_gamma": float((r[:, 1] >= GAMMA).mean()),
                              "ensemble_at_gamma": float((r[:, 2] >= GAMMA).mean()),
                              "sigma_median": float(np.median(r[:, 1])), "ensemble_median": float(np.median(r[:, 2]))}
        print(name, json.dumps(out["types"][name]))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.out, out)


if __name__ == "__main__":
    main()
