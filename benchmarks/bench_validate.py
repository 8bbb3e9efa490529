"""Benchmark of the robot-in-the-loop check: seconds per tool (CoACD + IK + rollout) and a CoACD cache hit.

Pairs are sampled as the dataset does (``sim.scenarios``): for each scenario type A-E, tasks and
tools are drawn until ``--per-type`` pairs are 2D-feasible and as many infeasible. A feasible
pair is validated from the 2D check's proving pose, then, if that fails, from the best-ranked
poses of the same set (``validate.poses``); an infeasible one searches the set. Every pair is run
with a cold CoACD cache (fresh folder), then the hull lookup is repeated to time a cache hit. A second group, "decoded", perturbs subdivided tool
meshes (about 2,000 faces, 1.5 mm noise) to stand in for decoder output.

    python benchmarks/bench_validate.py --out docs/benchmarks/validate.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time

from sim import gl

gl.configure()

import numpy as np
import trimesh

from models.tools import footprint, tool_mesh
from sim.dataset.store import write_json
from sim.feasibility import check
from sim.scenarios import SCENARIO_TYPES, sample_task, sample_tool
from validate import ValidateConfig, run_tool
from validate.hulls import HullConfig, convex_hulls
from validate.intake import intake
from validate.poses import PoseSearchConfig


def pairs(per_type: int, seed: int) -> list[tuple[str, object, object, object]]:
    """(type, task, tool spec, 2D verdict) with ``per_type`` feasible and infeasible pairs per type."""
    rng = np.random.default_rng(seed)
    out = []
    for scenario in SCENARIO_TYPES:
        want = {True: per_type, False: per_type}
        for _ in range(2000):
            if not any(want.values()):
                break
            task, tool = sample_task(scenario, rng), sample_tool(rng)
            verdict = check(task, footprint(tool))
            if want[verdict.feasible]:
                want[verdict.feasible] -= 1
                out.append((scenario, task, tool, verdict))
    return out


def decoded_like(tool, rng: np.random.Generator) -> trimesh.Trimesh:
    mesh = tool_mesh(tool)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.02)
    return trimesh.Trimesh(v + rng.normal(scale=0.0015, size=v.shape), f, process=False)


def summary(xs: list[float]) -> dict[str, float]:
    xs = sorted(xs)
    return {"n": len(xs), "median_s": statistics.median(xs), "p90_s": float(np.percentile(xs, 90)),
            "mean_s": statistics.fmean(xs), "max_s": xs[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/benchmarks/validate.json")
    ap.add_argument("--per-type", type=int, default=4, help="feasible (and as many infeasible) pairs per type")
    ap.add_argument("--decoded", type=int, default=6, help="decoder-like meshes")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    cache = tempfile.mkdtemp(prefix="coacd_bench_")
    # as in the cross-check: the proving pose first, then the ranked pose set if it fails
    cfg = ValidateConfig(hulls=HullConfig(cache_dir=cache), search=PoseSearchConfig(retry_given_pose=True))
    rows = []
    rng = np.random.default_rng(args.seed + 1)
    work = [(s, t, tool, v, tool_mesh(tool), "generated") for s, t, tool, v in pairs(args.per_type, args.seed)]
    work += [(s, t, tool, v, decoded_like(tool, rng), "decoded")
             for s, t, tool, v in pairs(1, args.seed + 2)[: args.decoded]]
    run_tool(work[0][1], work[0][4], work[0][3].pose, ValidateConfig(hulls=HullConfig(cache_dir=None)))  # warm-up
    for scenario, task, tool, v2d, mesh, group in work:
        t0 = time.perf_counter()
        verdict = run_tool(task, mesh, v2d.pose, cfg)
        total = time.perf_counter() - t0
        t1 = time.perf_counter()
        hit = convex_hulls(intake(mesh, cfg.intake), cfg.hulls)
        hit_s = time.perf_counter() - t1
        assert hit.cached
        rows.append({"group": group, "type": scenario, "kind": tool.kind, "faces": len(mesh.faces),
                     "feasible_2d": v2d.feasible, "sim": verdict.reason, "total_s": total, "cache_hit_s": hit_s,
                     **{k: v for k, v in verdict.stats.items() if k.startswith("t_")}})
        print(f"{group:9s} {scenario} {tool.kind:5s} 2D={v2d.feasible!s:5s} sim={verdict.reason:12s} "
              f"{total:.2f}s (hulls {verdict.stats['t_hulls']:.2f}s) hit {hit_s * 1000:.1f} ms", flush=True)

    gen = [r for r in rows if r["group"] == "generated"]
    result = {
        "benchmark": "validate: seconds per tool (intake + CoACD + scene + mink IK + MuJoCo rollout), cold cache",
        "command": "python benchmarks/bench_validate.py --out " + args.out,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_avg_1_5_15min_at_end": [round(x, 2) for x in os.getloadavg()]},
        "targets": {"median_s": 3.0, "cache_hit_s": 0.1},
        "per_tool": summary([r["total_s"] for r in gen]),
        "per_tool_decoded": summary([r["total_s"] for r in rows if r["group"] == "decoded"]),
        "coacd_cold": summary([r["t_hulls"] for r in rows]),
        "coacd_cache_hit": summary([r["cache_hit_s"] for r in rows]),
        "stages_median_s": {k: statistics.median(r[k] for r in gen if k in r)
                            for k in sorted({k for r in gen for k in r if k.startswith("t_")})},
        "verdicts": {reason: sum(r["sim"] == reason for r in gen) for reason in sorted({r["sim"] for r in gen})},
        "rows": rows,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("per_tool", "per_tool_decoded", "coacd_cold", "coacd_cache_hit",
                                             "stages_median_s", "verdicts")}, indent=2))


if __name__ == "__main__":
    main()
