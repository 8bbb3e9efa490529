"""Soft silhouette rasterizer: forward + backward time against the dense F x pixels form.

    python benchmarks/bench_rasterizer.py --out docs/benchmarks/rasterizer.json [--device cuda]

Target case (learning-stack issue, must-show 2): 32 silhouettes (16 meshes x 2 views, as a
training batch of 16 with 2 views each), 64 x 64, a 1,280-face icosphere (SoftRas' template
face count) of 0.5 m diameter (tool-sized, about 43 px across in the 0.75 m tool views), the
default sigma (SoftRas' 1e-4 NDC^2); the loss is the sum of the silhouettes. Also timed: the
decoder's default box template (``learning.template``) at the same batch, and the dense
reference of ``tests/learning/test_rasterizer.py`` on a smaller case, extrapolated to the
target by the number of (face, pixel) pairs. Figures are the median (and minimum) of
``--repeats`` runs after ``--warmup``, wall clock and this process's CPU time, at each torch
thread count of ``--threads``; the load average is recorded because the CPU machines are
shared. OpenMP's wait policy defaults to PASSIVE, as for ``toolsynth``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# Idle OpenMP threads sleep instead of spinning, as in ``toolsynth`` (toolsynth/cli.py): on the
# shared 2-core machine spinning threads made two-thread runs several times slower.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' dense reference

from learning.rasterizer import (
    DEFAULT_EPS,
    DEFAULT_SIGMA,
    _Plan,
    camera_tensors,
    cutoff_distance,
    project,
    soft_silhouette,
)
from models.cameras import tool_cameras, tool_topdown_camera
from sim.dataset.store import write_json
from toolsynth.cliutil import command_line

BATCH, VIEWS, SIZE = 16, 2, 64


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(fn, device: torch.device, repeats: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        _sync(device)
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        _sync(device)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"median_s": statistics.median(wall), "min_s": min(wall), "cpu_median_s": statistics.median(cpu)}


def _cameras(device: torch.device, seed: int = 0):
    rot, lookat, extent = camera_tensors([*tool_cameras(), tool_topdown_camera()], device=device)
    idx = torch.randint(0, 13, (BATCH, VIEWS), generator=torch.Generator().manual_seed(seed)).to(device)
    return rot[idx], lookat[idx], extent[idx]


def _batch(vertices, device: torch.device, seed: int = 0) -> torch.Tensor:
    """(BATCH, V, 3): the mesh with a random anisotropic scale of +-5% per sample."""
    g = torch.Generator().manual_seed(seed)
    v = torch.as_tensor(vertices, dtype=torch.float32)
    return (v[None] * (1 + 0.05 * torch.randn(BATCH, 1, 3, generator=g))).to(device)


def _case(vertices, faces, device: torch.device, repeats: int, warmup: int) -> dict:
    rot, lookat, extent = _cameras(device)
    v = _batch(vertices, device).requires_grad_()
    f = torch.as_tensor(faces, dtype=torch.long, device=device)

    def step() -> None:
        v.grad = None
        soft_silhouette(v, f, rot, lookat, extent, SIZE).sum().backward()

    def forward() -> None:
        with torch.no_grad():
            soft_silhouette(v, f, rot, lookat, extent, SIZE)

    with torch.no_grad():
        uv = project(v, rot, lookat, extent, SIZE).reshape(BATCH * VIEWS, -1, 2)
        plan = _Plan(uv, f, SIZE, cutoff_distance(DEFAULT_SIGMA, DEFAULT_EPS))
        coverage = float(soft_silhouette(v, f, rot, lookat, extent, SIZE).mean())
    return {
        "faces": int(f.shape[0]),
        "vertices": int(v.shape[1]),
        "silhouettes": BATCH * VIEWS,
        "size": SIZE,
        "sigma_px2": DEFAULT_SIGMA,
        "mean_silhouette": coverage,
        "tiles": plan.m,
        "tile_groups": len(plan.groups),
        "chunks": sum(len(g.chunks) for g in plan.groups),
        "face_pixel_pairs": sum(g.offx.shape[0] * (hi - lo) for g in plan.groups for lo, hi in g.chunks),
        "dense_pairs": int(f.shape[0]) * BATCH * VIEWS * SIZE**2,
        "forward_backward": _time(step, device, repeats, warmup),
        "forward_no_grad": _time(forward, device, repeats, warmup),
    }


def _dense(vertices, faces, device: torch.device, size: int, repeats: int) -> dict:
    from tests.learning.test_rasterizer import dense_soft_silhouette

    rot, lookat, extent = _cameras(device)
    v = _batch(vertices, device)[:1].requires_grad_()
    f = torch.as_tensor(faces, dtype=torch.long, device=device)

    def step() -> None:
        v.grad = None
        uv = project(v, rot[:1, :1], lookat[:1, :1], extent[:1, :1], size).reshape(1, -1, 2)
        dense_soft_silhouette(uv, f, size, DEFAULT_SIGMA).sum().backward()

    timing = _time(step, device, repeats, 1)
    pairs = int(f.shape[0]) * size**2
    target_pairs = int(f.shape[0]) * BATCH * VIEWS * SIZE**2
    return {"silhouettes": 1, "size": size, "faces": int(f.shape[0]), "face_pixel_pairs": pairs,
            "forward_backward": timing, "extrapolated_target_s": timing["median_s"] * target_pairs / pairs}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/rasterizer.json"))
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", default="1,2", help="comma-separated torch intra-op thread counts to time the target at")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--dense-size", type=int, default=32, help="image size of the dense reference run [px]")
    args = p.parse_args()
    device = torch.device(args.device)
    threads = [int(t) for t in args.threads.split(",")] if device.type == "cpu" else [torch.get_num_threads()]
    default_threads = torch.get_num_threads()
    load_before = os.getloadavg()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.25)
    from learning.template import TemplateConfig, make_template

    tv, tf = make_template(TemplateConfig())
    result: dict = {
        "command": command_line([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu",
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_default_threads": default_threads,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "target_s": 0.1,
        "icosphere_1280": {},
        "box_template": {},
        "dense_reference": {},
    }
    for n in threads:
        torch.set_num_threads(n)
        key = f"threads_{n}"
        result["icosphere_1280"][key] = _case(sphere.vertices, sphere.faces, device, args.repeats, args.warmup)
        result["box_template"][key] = _case(tv, tf, device, args.repeats, args.warmup)
        result["dense_reference"][key] = _dense(sphere.vertices, sphere.faces, device, args.dense_size,
                                                max(2, args.repeats // 10))
    torch.set_num_threads(default_threads)
    best = min(r["forward_backward"]["median_s"] for r in result["icosphere_1280"].values())
    dense = min(r["extrapolated_target_s"] for r in result["dense_reference"].values())
    at_default = result["icosphere_1280"].get(f"threads_{default_threads}", {}).get("forward_backward", {})
    result["best_median_s"] = best
    result["dense_extrapolated_best_s"] = dense
    result["speedup_vs_dense"] = dense / best  # each at its fastest thread count
    result["speedup_vs_dense_same_threads"] = {
        k: result["dense_reference"][k]["extrapolated_target_s"] / r["forward_backward"]["median_s"]
        for k, r in result["icosphere_1280"].items()}
    result["meets_target_at_default_threads"] = bool(at_default) and at_default["median_s"] <= result["target_s"]
    result["load_average_before"] = list(load_before)
    result["load_average_after"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
