"""Two imagination runs compared instance by instance, as JSON: does a setting beat another?

    python benchmarks/paired_runs.py --pair runs/b:task-driven runs/a:task-driven \
        --pair runs/c:task-unaware runs/a:task-unaware --out docs/benchmarks/paired_val.json

Each ``RUN:METHOD`` names a ``toolsynth eval`` output folder and one of its imagination methods;
the verdicts are read from the mesh sidecars (``RUN/meshes/METHOD/*.json``), or from the robot
check's ``RUN/imagined_sim.json`` where the meshes are not kept. Each ``--pair A B``
compares A with B on the instances both ran (they must be the same set): the difference of
their success rates, A minus B, per type and in all, with its 95% interval and McNemar's exact
p (``learning.stats.paired_difference``). Two settings whose intervals overlap can still differ
clearly pair by pair, and a gain inside the intervals can still be chance.

With ``--judge both`` an instance succeeds only if its tool passes the 2D check and the JACO arm
presses the button with it, read from each run's ``imagined_sim.json``; every 2D-successful
tool must have been run there (``toolsynth validate --imagined`` without ``--per-type``). A tool
the robot check could not take in (an ``error`` row) counts as a failure, as in that report's share.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learning.checkpoint import write_json
from learning.errors import LearningError
from learning.stats import paired_by_type
from toolsynth.cliutil import command_line


def outcomes(spec: str, judge: str = "2d") -> tuple[dict[int, bool], dict[int, str]]:
    """``RUN:METHOD`` -> (instance index -> passed the 2D check, instance index -> type), from the
    mesh sidecars, or for a run whose meshes are not kept, from the rows of its robot check
    (``RUN/imagined_sim.json``, ``toolsynth validate --imagined``), which list every imagined tool;
    with ``judge`` "both", passed the 2D check and the robot check (``robot_outcomes``)."""
    run, _, method = spec.rpartition(":")
    if judge == "both":
        return robot_outcomes(run, method)
    folder = Path(run) / "meshes" / method
    sidecars = [json.loads(f.read_text()) for f in sorted(folder.glob("[0-9]*.json"))]
    if run and sidecars:
        return ({s["index"]: bool(s["verdict"]["feasible"]) for s in sidecars},
                {s["index"]: s["task"]["scenario"] for s in sidecars})
    report = Path(run) / "imagined_sim.json"
    rows = [r for r in json.loads(report.read_text())["rows"] if r["method"] == method] if report.is_file() else []
    if not run or not rows:
        raise LearningError(f"{spec}: expected RUN:METHOD with mesh sidecars in {folder}/*.json or {method}'s "
                            f"rows in {report}, found neither")
    return {r["index"]: bool(r["feasible_2d"]) for r in rows}, {r["index"]: r["type"] for r in rows}


def robot_outcomes(run: str, method: str) -> tuple[dict[int, bool], dict[int, str]]:
    """Instance index -> passed the 2D check and pressed the button in the robot check, and index
    -> type, from ``RUN/imagined_sim.json``."""
    report = Path(run) / "imagined_sim.json"
    rows = [r for r in json.loads(report.read_text())["rows"] if r["method"] == method] if report.is_file() else []
    if not rows:
        raise LearningError(f"{run}:{method}: --judge both needs {method}'s rows in {report}, found none")
    unrun = [r["key"] for r in rows if r["feasible_2d"] and "sim" not in r]
    if unrun:
        raise LearningError(f"{report}: {len(unrun)} of {method}'s 2D-successful tools were not run with the arm "
                            f"(e.g. {unrun[0]}); run toolsynth validate --imagined without --per-type")
    return ({r["index"]: bool(r["feasible_2d"] and r["sim"]["success"]) for r in rows},
            {r["index"]: r["type"] for r in rows})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pair", nargs=2, action="append", required=True, metavar=("A", "B"),
                   help="RUN:METHOD RUN:METHOD, A compared with B; repeat for more pairs")
    p.add_argument("--judge", choices=("2d", "both"), default="2d",
                   help="2d: the 2D check's verdict; both: the 2D check and the robot check (imagined_sim.json)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    try:
        rows = [compare(x, y, a.judge) for x, y in a.pair]
    except LearningError as e:
        sys.exit(f"error: {e}")
    write_json(a.out, {"command": command_line(), "judge": a.judge, "comparisons": rows})


def compare(spec_a: str, spec_b: str, judge: str = "2d") -> dict:
    """A's outcomes against B's, per type and in all."""
    (a, types), (b, _) = outcomes(spec_a, judge), outcomes(spec_b, judge)
    if set(a) != set(b):
        raise LearningError(f"{spec_a} ran {len(a)} instances and {spec_b} {len(b)}; compare runs of the same "
                            f"instances (same split, --n and seed)")
    idx = sorted(a)
    diffs = paired_by_type([a[i] for i in idx], [b[i] for i in idx], [types[i] for i in idx])
    print(f"{spec_a} − {spec_b}: {diffs['total'].percent()} points, p = {diffs['total'].p_value:.2g}", flush=True)
    return {"a": spec_a, "b": spec_b, **{k: v.to_dict() for k, v in diffs.items()}}


if __name__ == "__main__":
    main()
