"""How much the robot check's verdicts rest on its tuning constants.

The tracking gain, the plan's speeds and settle time, the IK's damping, margin and tolerance and
the press tilt are set by hand (their docstrings say why), not taken from a datasheet. This probe runs the same tools with each of them halved and doubled (or switched off)
and counts the verdicts that change against the shipped settings: on balanced pairs of a dataset
split (the cross-check's selection, dataset tools from their 2D proving pose) and on the
2D-feasible imagined tools of a ``toolsynth eval`` folder (decoded meshes, from their 2D pose).

    python benchmarks/robot_constants_probe.py --data data --split val --n 200 \
        --imagined EVAL_DIR --per-type 20 --workers 2 --out docs/benchmarks/robot_constants.json
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from collections import Counter

from sim import gl

gl.configure()

from models import world
from sim.dataset.store import write_json
from validate import ValidateConfig, run_batch
from validate.batch import BatchItem
from validate.dataset import open_split, select_pairs, split_dir
from validate.imagined import entries_to_run, load_entries
from validate.poses import PoseSearchConfig


def variants(base: ValidateConfig) -> dict[str, ValidateConfig]:
    """Each hand-set constant halved and doubled (or off), one at a time."""
    plan, ik, roll = base.plan, base.plan.ik, base.rollout
    out = {"shipped": base}

    def put(name: str, **parts) -> None:
        out[name] = dataclasses.replace(base, **parts)

    for f in (0.5, 2.0):
        put(f"kp x{f:g}", rollout=dataclasses.replace(roll, kp=roll.kp * f))
        put(f"descent_speed x{f:g}", plan=dataclasses.replace(plan, descent_speed=plan.descent_speed * f))
        put(f"press_speed x{f:g}", plan=dataclasses.replace(plan, press_speed=plan.press_speed * f))
        put(f"ik damping x{f * f:g}", plan=dataclasses.replace(plan, ik=dataclasses.replace(ik, damping=ik.damping * f * f)))
        put(f"ik min_distance x{f:g}", plan=dataclasses.replace(plan, ik=dataclasses.replace(ik, min_distance=ik.min_distance * f)))
    put("settle_time 0", plan=dataclasses.replace(plan, settle_time=0.0))
    put("settle_time x2", plan=dataclasses.replace(plan, settle_time=plan.settle_time * 2))
    put("ik position_tolerance x0.5", plan=dataclasses.replace(
        plan, ik=dataclasses.replace(ik, position_tolerance=ik.position_tolerance * 0.5)))
    put("no press tilt (max_tilt 0)", plan=dataclasses.replace(plan, max_tilt=0.0))
    return out


def items(args) -> list[tuple[str, BatchItem, bool]]:
    """(group, item, 2D verdict) for the dataset pairs and the imagined tools."""
    out = []
    if args.data:
        pairs, _ = select_pairs(open_split(split_dir(args.data, args.split)), args.n)
        out += [("dataset", p.item(), p.feasible_2d) for p in pairs]
    if args.imagined:
        entries = load_entries(args.imagined)
        keep = entries_to_run(entries, True, args.per_type)
        out += [("imagined", e.item(), True) for e in entries if e.key in keep]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="dataset root")
    ap.add_argument("--split", default="val")
    ap.add_argument("--n", type=int, default=200, help="balanced dataset pairs")
    ap.add_argument("--imagined", help="a toolsynth eval output folder")
    ap.add_argument("--per-type", type=int, default=20, help="2D-feasible imagined tools per method x type")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="docs/benchmarks/robot_constants.json")
    args = ap.parse_args()
    if not (args.data or args.imagined):
        ap.error("give --data, --imagined or both")

    # as the cross-check and the imagined check run: the given pose, then ranked ones
    base = ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    work = items(args)
    print(f"{len(work)} tools: {dict(Counter(g for g, _, _ in work))}", flush=True)
    runs = {}
    for name, cfg in variants(base).items():
        t0 = time.perf_counter()
        results = run_batch([it for _, it, _ in work], args.workers, cfg)
        runs[name] = {"reasons": {r.key: r.verdict.reason for r in results}, "wall_s": time.perf_counter() - t0}
        print(f"{name:28s} {runs[name]['wall_s']:6.1f} s  "
              f"{dict(Counter(runs[name]['reasons'].values()))}", flush=True)

    shipped = runs["shipped"]["reasons"]
    groups = {it.key: g for g, it, _ in work}
    label = {it.key: f for _, it, f in work}
    summary = {}
    for name, run in runs.items():
        row = {"wall_s": round(run["wall_s"], 1)}
        for g in sorted(set(groups.values())):
            keys = [k for k in shipped if groups[k] == g]
            flips = [k for k in keys if run["reasons"][k] != shipped[k]]
            success = sum(run["reasons"][k] == "success" for k in keys)
            row[g] = {"tools": len(keys), "success": success,
                      "agree_2d": sum((run["reasons"][k] == "success") == label[k] for k in keys),
                      "verdicts_changed": len(flips),
                      "changed": {k: f"{shipped[k]} -> {run['reasons'][k]}" for k in flips}}
        summary[name] = row
    result = {
        "probe": "robot check verdicts with each hand-set constant halved and doubled, against the shipped settings",
        "command": "python " + " ".join(sys.argv),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "shipped": {"kp": base.rollout.kp, "descent_speed": base.plan.descent_speed, "press_speed": base.plan.press_speed,
                    "settle_time": base.plan.settle_time, "ik_damping": base.plan.ik.damping,
                    "ik_min_distance": base.plan.ik.min_distance, "ik_position_tolerance": base.plan.ik.position_tolerance,
                    "max_tilt_rad": base.plan.max_tilt, "button_damping": world.BUTTON_DAMPING},
        "variants": summary,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_json(args.out, result)
    for name, row in summary.items():
        print(f"{name:28s} " + "  ".join(f"{g}: {row[g]['success']}/{row[g]['tools']} success, "
                                         f"{row[g]['verdicts_changed']} changed" for g in row if g != "wall_s"))


if __name__ == "__main__":
    main()
