"""Why an imagined tool fails: the edit that would have made it pass, and whether σ wanted it. As JSON.

    toolsynth eval ... --imagination-split val --out RUN       # any imagination run; its meshes/
    python benchmarks/failure_anatomy.py --run RUN --out docs/benchmarks/failure_anatomy.json

For every imagined mesh of ``RUN/meshes/<method>/`` the 2D check rejected, its top-down polygon
(``learning.judge.topdown_polygon``, as judged) is edited in the tool's own frame and judged
again on its task. The first edit of ``EDITS`` that passes names the failure: the hook on the
other side (mirror in x), a longer hook or wider tool (x 1.25), a longer tool (y 1.25), a
thinner one (x 0.75); ``none`` if no single edit passes. A failure is also counted as
``stick`` when its polygon fills more than ``STICK_FILL`` of its smallest enclosing rectangle
(no hook at all). Meshes rejected as defective before the 2D check (``learning.judge``) are
counted as ``defect``.

For the mirror failures, σ is asked about both: the rejected mesh and its mirror image are
rendered in tool view 0 (``sim.render.render_tool_views``), encoded by ψ and scored with the
task by the run's σ (the least convinced σ of its ensemble, as imagination follows). If σ
scores the rejected side higher, no search in z_T would have turned the hook: σ chose the side.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import torch
import trimesh
from shapely import affinity
from tqdm import tqdm

from learning.checkpoint import load_model, write_json
from learning.ensemble import load_sigmas
from learning.judge import topdown_polygon
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import task_tensor, tool_tensors
from sim.feasibility import REASON_COLLIDES, REASON_NOT_BEHIND, check
from sim.render import render_tool_views
from sim.specs import TaskSpec
from toolsynth.cliutil import command_line

#: name -> (x scale, y scale) of the polygon about the tool frame's origin, tried in this order.
EDITS = {"mirror": (-1.0, 1.0), "x1.25": (1.25, 1.0), "y1.25": (1.0, 1.25), "x0.75": (0.75, 1.0)}
CHECK_REASONS = (REASON_COLLIDES, REASON_NOT_BEHIND)  # the 2D check's rejections
STICK_FILL = 0.8  # an L-hook of the dataset's ranges fills at most about half of its rectangle
#: E's two layouts by their number of boxes (``sim.scenarios.sample_e``): a wall closed on one side with
#: a passage on the other (2), or a wall with both ends narrowed to passages (3).
E_LAYOUTS = {2: "one side closed", 3: "both ends narrowed"}


def mirrored(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    out = mesh.copy()
    out.vertices[:, 0] *= -1
    out.invert()  # keep the faces' winding outward
    return out


@torch.no_grad()
def sigma_of(model, sigmas, z_task: torch.Tensor, mesh: trimesh.Trimesh) -> float:
    rgb, sil = render_tool_views(mesh, 0)
    h = torch.cat([z_task, model.encode_tool(*tool_tensors(rgb[:1], sil[:1], model.cfg.view_size))], 1)
    return min(float(torch.softmax(s(h), 1)[0, 1]) for s in sigmas)


def anatomy(run: Path, method: str, reader: SplitReader, model, sigmas) -> dict:
    per_type: dict[str, Counter] = defaultdict(Counter)
    prefer: dict[str, list] = defaultdict(list)
    layouts: dict[str, Counter] = defaultdict(Counter)
    for side in tqdm(sorted((run / "meshes" / method).glob("[0-9]*.json")), desc=method, disable=None):
        rec = json.loads(side.read_text())
        t = rec["task"]["scenario"]
        per_type[t]["n"] += 1
        layout = E_LAYOUTS.get(len(rec["task"]["obstacles"])) if t == "E" else None
        if layout:
            layouts[layout]["n"] += 1
        if rec["verdict"]["feasible"]:
            continue
        per_type[t]["failed"] += 1
        if layout:
            layouts[layout]["failed"] += 1
        per_type[t]["sigma_reached"] += bool(rec["sigma_reached"])
        if rec["verdict"]["reason"] not in CHECK_REASONS:  # a defective mesh, never given to the 2D check
            per_type[t]["defect"] += 1
            continue
        mesh = trimesh.load(side.with_suffix(".obj"), process=False)
        poly = topdown_polygon(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        task = TaskSpec.from_dict(rec["task"])
        per_type[t]["stick"] += poly.area > STICK_FILL * poly.minimum_rotated_rectangle.area
        fix = next((k for k, (sx, sy) in EDITS.items()
                    if check(task, affinity.scale(poly, sx, sy, origin=(0, 0))).feasible), "none")
        per_type[t][fix] += 1
        if fix == "mirror":
            z_task = model.encode_task(task_tensor(reader.task_image(rec["index"])[None]))
            prefer[t].append([sigma_of(model, sigmas, z_task, mesh), sigma_of(model, sigmas, z_task, mirrored(mesh))])
    out = {}
    for t in sorted(per_type):
        row = {k: per_type[t][k] for k in ("n", "failed", "sigma_reached", "stick", *EDITS, "none", "defect")}
        pairs = np.array(prefer[t]).reshape(-1, 2)
        row["mirror_sigma_prefers_rejected"] = int((pairs[:, 0] > pairs[:, 1]).sum())
        row["mirror_sigma_pairs"] = np.round(pairs, 3).tolist()
        if t == "E":
            row["layouts"] = {k: dict(layouts[k]) for k in E_LAYOUTS.values()}
        out[t] = row
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", type=Path, nargs="+", required=True, help="toolsynth eval output directories")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    out: dict = {"command": command_line(), "machine": platform.processor() or platform.machine(),
                 "edits": EDITS, "stick_fill": STICK_FILL, "runs": {}}
    for run in a.run:
        table = json.loads((run / "table1.json").read_text())
        cfg = table["config"]
        reader = SplitReader(Path(cfg["data"]) / cfg["imagination_split"])
        for method in cfg["methods"]:
            ck = table["checkpoints"][method]
            model, _ = load_model(ck["path"])
            model.requires_grad_(False)
            sigmas = load_sigmas(ck["sigmas"], model) if ck.get("sigmas") else [model.classifier]
            out["runs"][f"{run}:{method}"] = {"checkpoint": ck["path"], "sigmas": ck.get("sigmas"),
                                              "split": cfg["imagination_split"],
                                              "types": anatomy(run, method, reader, model, sigmas)}
            print(run, method, json.dumps(out["runs"][f"{run}:{method}"]["types"]), flush=True)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.out, out)


if __name__ == "__main__":
    main()
