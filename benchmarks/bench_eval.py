"""Evaluation cost: the wall time of a finished ``toolsynth eval`` run, per phase, as JSON.

    toolsynth eval --checkpoints TD.pt TU.pt --data data --out docs/results/eval
    python benchmarks/bench_eval.py --table docs/results/eval/table1.json --command "toolsynth eval ..." \
        --out docs/benchmarks/eval.json

The evaluation itself is timed by ``learning.experiments.run_eval`` (``timings`` in its
table1.json); this records those phases with the machine, the instance counts and the
imagination cost per instance-step, and compares the total with the 15-minute target.

``--floor`` also measures what the random walk cannot go below on this machine: each step is one
forward and one backward pass of σ (with respect to z_T only) over every instance, two
multiply-adds per weight of σ's two large layers (its 2-way output layer is negligible). The
floor divides that work by the measured float32 matrix-multiply rate at those shapes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from sim.dataset.store import write_json

TARGET_S = 15 * 60  # the whole evaluation on 2 CPU cores
# σ's layers a z_T gradient passes through (appendix B; z_G's share of the first is constant)
SIGMA_TOOL_LAYERS = ((512, 1024), (1024, 512))


def matmul_floor(instances: int, steps: int, repeats: int = 50) -> dict:
    """Measured float32 GEMM throughput at σ's shapes and the random walk's least possible time."""
    a = torch.randn(instances, 1024)
    w = torch.randn(1024, 512)
    for _ in range(5):
        a @ w
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ w
    flops_per_s = 2 * instances * 1024 * 512 / ((time.perf_counter() - t0) / repeats)
    flops_per_step = 4 * instances * sum(i * o for i, o in SIGMA_TOOL_LAYERS)  # forward + input gradient
    return {"gemm_gflops": flops_per_s / 1e9, "random_walk_flops_per_step": flops_per_step,
            "random_walk_floor_s": steps * flops_per_step / flops_per_s}


def cpu_model() -> str:
    """The CPU's model name (Linux), else the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def summarise(table: dict, command: str) -> dict:
    if table.get("resumed"):  # its total would leave out the parts a stopped run did
        raise SystemExit(f"the evaluation resumed a stopped run ({', '.join(table['resumed'])} done before): "
                         f"time a whole run, into a new --out")
    t = table["timings"]
    img = table["imagination"]
    out = {"command": command, "machine": cpu_model(), "cpu_count": os.cpu_count(),
           "torch": torch.__version__, "threads": torch.get_num_threads(),
           "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
           "instances": {"selection": table["n_selection"], "imagination": table["n_imagination"]},
           "max_steps": table["config"]["max_steps"], "optimizer": table["config"].get("optimizer", "sgd"),
           "timings_s": {k: round(v, 1) for k, v in t.items()}, "total_minutes": t["total_s"] / 60,
           "peak_memory_gb": table.get("peak_memory_gb"),
           "target_minutes": TARGET_S / 60, "meets_target": t["total_s"] <= TARGET_S, "median_steps": {}}
    for method, r in img.items():
        if "median_steps" in r:
            out["median_steps"][method] = r["median_steps"]
    if "random-walk_imagine_s" in t and img.get("random-walk", {}).get("median_steps") == table["config"]["max_steps"]:
        # the random walk never stops early: its time over all instance-steps is the per-step cost
        steps = table["n_imagination"] * table["config"]["max_steps"]
        out["random_walk_us_per_instance_step"] = 1e6 * t["random-walk_imagine_s"] / steps
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--table", type=Path, required=True, help="table1.json of a finished toolsynth eval")
    p.add_argument("--command", required=True, help="the toolsynth eval command that wrote it")
    p.add_argument("--note", default="", help="free text recorded with the figures (e.g. machine load)")
    p.add_argument("--floor", action="store_true", help="also measure the random walk's floor on this machine")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/eval.json"))
    args = p.parse_args()
    result = summarise(json.loads(args.table.read_text()), args.command)
    if args.floor:
        result["floor"] = matmul_floor(result["instances"]["imagination"], result["max_steps"])
    result["load_average_now"] = os.getloadavg()
    if args.note:
        result["note"] = args.note
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
