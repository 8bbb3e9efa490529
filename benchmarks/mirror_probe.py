"""Does the task's mirror symmetry help σ? Test-time averaging over mirror images and views, as JSON.

    python benchmarks/mirror_probe.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        assets/checkpoints/task-unaware-hardened.pt --data data --out docs/benchmarks/mirror_probe.json

The world is symmetric in x (workspace, task camera and the 2D check), and the twelve tool views
are a ring of azimuths every 30°, so a tool view flipped left to right is a view of the mirrored
tool, and a flipped task image the mirrored task. Two questions, on val only:

- **Prediction**: σ's accuracy on all val (task, tool) items from the input view alone, averaged
  with the mirrored pair (task and view both flipped), over all twelve views, and both.
- **Imagination** (``--imagine``): the hook side is what most E failures get wrong
  (``docs/benchmarks/failure_anatomy.json``), so imagine each infeasible val E item from its
  warm start and from the mirrored warm start (the checkpoint's stored settings, as ``toolsynth
  imagine``), and keep the one σ scores higher.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from learning.checkpoint import load_model, write_json
from learning.experiments import imagination_instances
from learning.imagination import ImagineConfig
from learning.judge import judge_meshes
from learning.latent import decode, imagine_in_region, stored_imagination, task_bound_logits
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import N_VIEWS, ToolTaskDataset, task_tensor, tool_tensors
from sim.specs import SCENARIO_TYPES
from toolsynth.cliutil import command_line


def input_views(reader) -> np.ndarray:
    """The input view of every item: the first of the two views ``ToolTaskDataset`` draws for it."""
    dataset = ToolTaskDataset(reader)
    return np.array([int(dataset[i]["view_index"][0]) for i in range(len(reader))])


@torch.no_grad()
def view_probabilities(model, reader, batch: int = 50) -> np.ndarray:
    """(N, 12, 2) σ's success probability per item and view, as given and mirrored."""
    n = len(reader)
    out = np.zeros((n, N_VIEWS, 2))
    for s in range(0, n, batch):
        idx = list(range(s, min(n, s + batch)))
        task = task_tensor(np.stack([reader.task_image(i) for i in idx]))
        views = [reader.tool_views(int(reader.tool_ids[i][0]), np.arange(N_VIEWS)) for i in idx]
        rgb, sil = tool_tensors(np.concatenate([v[0] for v in views]), np.concatenate([v[1] for v in views]),
                                model.cfg.view_size)
        for k, flip in enumerate((lambda x: x, lambda x: x.flip(-1))):
            zg = model.encode_task(flip(task)).repeat_interleave(N_VIEWS, 0)
            p = model.success_probability(zg, model.encode_tool(flip(rgb), flip(sil)))
            out[idx, :, k] = p.view(len(idx), N_VIEWS).numpy()
    return out


def accuracy(p: np.ndarray, labels: np.ndarray, scenario: np.ndarray) -> dict[str, float]:
    right = (p >= 0.5) == labels.astype(bool)
    out = {t: round(100 * float(right[scenario == k].mean()), 2) for k, t in enumerate(SCENARIO_TYPES)}
    out["A-D"] = round(100 * float(right[scenario < 4].mean()), 2)
    return out


def prediction(model, reader) -> dict[str, dict[str, float]]:
    labels = np.asarray(reader.labels).reshape(len(reader), -1)[:, 0]
    scenario = np.asarray(reader.scenario)
    p, rows = view_probabilities(model, reader), np.arange(len(reader))
    v0 = input_views(reader)
    return {"input view": accuracy(p[rows, v0, 0], labels, scenario),
            "input view, mirrored": accuracy(p[rows, v0, 1], labels, scenario),
            "input view + mirror": accuracy(p[rows, v0].mean(1), labels, scenario),
            "12 views": accuracy(p[:, :, 0].mean(1), labels, scenario),
            "12 views + mirror": accuracy(p.mean((1, 2)), labels, scenario)}


def imagination(model, ck, reader, types: str) -> dict:
    """Imagination from the warm start and from its mirror image, for the infeasible items of ``types``."""
    idx = [i for i in imagination_instances(reader, 250) if SCENARIO_TYPES[int(reader.scenario[i])] in types]
    v0 = input_views(reader)
    views = [reader.tool_views(int(reader.tool_ids[i][0]), [int(v0[i])]) for i in idx]
    rgb, sil = tool_tensors(np.concatenate([v[0] for v in views]), np.concatenate([v[1] for v in views]),
                            model.cfg.view_size)
    with torch.no_grad():
        zg = model.encode_task(task_tensor(np.stack([reader.task_image(i) for i in idx])))
        starts = {"warm start": model.encode_tool(rgb, sil), "mirrored": model.encode_tool(rgb.flip(-1), sil.flip(-1))}
    region, lr = stored_imagination(ck)
    tasks = [reader.task(i) for i in idx]
    faces, template = model.faces.numpy(), model.decoder.template_vertices.numpy()
    runs = {}
    for name, z0 in starts.items():
        res = imagine_in_region(task_bound_logits(model, zg), z0, ImagineConfig(lr=lr), region)
        ok = np.array([v.feasible for v, _ in judge_meshes(tasks, decode(model, res.z), faces, template)])
        runs[name] = (ok, res.prob.numpy())
    (a, pa), (b, pb) = runs["warm start"], runs["mirrored"]
    chosen = np.where(pb > pa, b, a)
    pct = lambda x: round(100 * float(np.mean(x)), 1)
    return {"types": types, "n": len(idx), "success": {"warm start": pct(a), "mirrored": pct(b),
                                                       "either (an oracle's pick)": pct(a | b),
                                                       "the one σ scores higher": pct(chosen)},
            "only the warm start": int((a & ~b).sum()), "only the mirrored": int((b & ~a).sum()),
            "sigma_prefers_mirrored": int((pb > pa).sum())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, nargs="+", required=True, help="task-driven / task-unaware checkpoints")
    p.add_argument("--data", type=Path, required=True, help="dataset root (its val split is used)")
    p.add_argument("--imagine", default="E", help="scenario types imagined from both warm starts ('' = none)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    reader = SplitReader(args.data / "val")
    t0 = time.perf_counter()
    result: dict = {"command": command_line(), "threads": args.threads, "torch": torch.__version__,
                    "checkpoints": {}}
    for path in args.checkpoint:
        model, ck = load_model(path)
        model.requires_grad_(False)
        entry: dict = {"stage": ck.stage, "prediction": prediction(model, reader)}
        if args.imagine and ck.stage == "task-driven":
            entry["imagination"] = imagination(model, ck, reader, args.imagine)
        result["checkpoints"][str(path)] = entry
        print(path, entry, flush=True)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    write_json(args.out, result)


if __name__ == "__main__":
    main()
