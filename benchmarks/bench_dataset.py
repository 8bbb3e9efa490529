"""Benchmark: build all four splits at the paper's sizes and record wall time, images/s, disk size.

    python benchmarks/bench_dataset.py --out data --workers 2 --json docs/benchmarks/dataset.json

Runs ``toolsynth data build`` for each split as a separate process (as a user would), so the
time includes interpreter start-up and worker spawn. An existing complete split is rebuilt
only with ``--fresh``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

from sim.dataset.store import write_json
from toolsynth.cliutil import command_line

SPLITS = ("train", "val", "test-selection", "test-imagination")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("data"))
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=Path("docs/benchmarks/dataset.json"))
    p.add_argument("--fresh", action="store_true", help="delete the splits first")
    args = p.parse_args()
    results = {}
    t_all = time.perf_counter()
    for split in SPLITS:
        if args.fresh:
            shutil.rmtree(args.out / split, ignore_errors=True)
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "toolsynth.cli", "data", "build", "--split", split,
                              "--out", str(args.out), "--seed", str(args.seed), "--workers", str(args.workers),
                              "--quiet"], check=False, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if out.returncode:
            print(out.stderr, file=sys.stderr)
            return out.returncode
        m = json.loads((args.out / split / "manifest.json").read_text())
        n_img = m["library"] * 26 + m["n_tasks"]  # 13 views x (RGB + silhouette) per tool, 1 task image per task
        results[split] = {"wall_s": round(wall, 1), "tasks": m["n_tasks"], "library_tools": m["library"],
                          "images": n_img, "images_per_s": round(n_img / wall, 1),
                          "disk_mb": round(m["bytes"] / 1e6, 1), "fingerprint": m["fingerprint"]}
        print(split, results[split], flush=True)
    total = time.perf_counter() - t_all
    report = {
        "command": command_line(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                    "mujoco_gl": os.environ.get("MUJOCO_GL", "auto")},
        "workers": args.workers, "splits": results, "total_wall_s": round(total, 1),
        "total_images": sum(r["images"] for r in results.values()),
        "total_disk_mb": round(sum(r["disk_mb"] for r in results.values()), 1),
    }
    report["images_per_s"] = round(report["total_images"] / total, 1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.json, report)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
