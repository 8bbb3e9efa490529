"""Benchmark: how long ``toolsynth <command> --help`` takes, each as a fresh process, as JSON.

    python benchmarks/bench_cli.py --repeats 5 --out docs/benchmarks/cli_help.json

Every subcommand's flags come from config dataclasses in modules that import neither torch nor
the mesh libraries (``learning/*_config.py``), so a help page should not wait for them; the
target is one second. Each command runs ``--repeats`` times; the median is reported.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench_eval import cpu_model

from sim.dataset.store import write_json
from toolsynth.cliutil import command_line

COMMANDS = ([], ["demo"], ["data", "build"], ["data", "info"], ["data", "show"], ["train"], ["refine-decoder"],
            ["eval"], ["harden"], ["ensemble"], ["imagine"], ["validate"], ["doctor"])
TARGET_S = 1.0


def help_seconds(command: list[str], repeats: int) -> list[float]:
    """Wall-clock seconds of ``repeats`` runs of ``toolsynth COMMAND --help`` in new interpreters."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "toolsynth.cli", *command, "--help"], check=True,
                       stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="runs per command (the median is reported)")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks/cli_help.json"))
    args = p.parse_args()
    medians = {}
    for command in COMMANDS:
        name = " ".join(command) or "(top level)"
        medians[name] = statistics.median(help_seconds(command, args.repeats))
        print(f"toolsynth {name} --help: {medians[name]:.2f} s")
    write_json(args.out, {"command": command_line(), "machine": cpu_model(), "cpu_count": os.cpu_count(), "repeats": args.repeats,
                          "median_s": {k: round(v, 3) for k, v in medians.items()}, "slowest_s": round(max(medians.values()), 3),
                          "target_s": TARGET_S, "meets_target": max(medians.values()) <= TARGET_S,
                          "load_average_now": os.getloadavg()})


if __name__ == "__main__":
    main()
