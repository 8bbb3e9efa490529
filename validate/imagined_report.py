"""The report of the robot check of imagined tools (``validate.imagined``): per method x type, the
share of the 2D-feasible tools the arm pressed the button with, as ``imagined_sim.json`` and
``imagined_sim.md``."""

from __future__ import annotations

import math
import os
import statistics
from collections import Counter
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import binomtest

from sim.dataset.store import write_text
from sim.specs import SCENARIO_TYPES
from validate.report import meta_header, sim_dict, write_rows_json
from validate.verdict import ERROR

if TYPE_CHECKING:
    from validate.imagined import ImaginedRow

#: Report file names in ``out``.
JSON_NAME, MD_NAME = "imagined_sim.json", "imagined_sim.md"


def wilson(k: int, n: int) -> tuple[float, float] | None:
    """The 95% Wilson score interval of a share ``k / n`` (None when n = 0): unlike Table 1's normal
    approximation it stays inside [0, 1] for shares near 1, as the arm's are."""
    if n == 0:
        return None
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def summarize_imagined(rows: list[ImaginedRow]) -> dict:
    """Per method, per type and ``all``: counts, the share of 2D-feasible tools the arm pressed with, reasons.

    Keys per cell: ``imagined`` (tools), ``feasible_2d``, ``sim_run`` (2D-feasible tools run in
    sim: all of them unless a per-type cap drew a sample), ``validated`` (run without an error),
    ``errors``, ``sim_success``, ``share`` (sim successes / ``sim_run``; an error counts as a
    failure), ``share_ci95`` (Wilson), ``share_validated`` (sim successes / validated),
    ``success_2d_and_sim`` (``share`` x the 2D-feasible share of all imagined tools: Table 1's rate
    with the robot as a second judge), ``sim_reasons`` (the verdicts of the 2D-feasible tools run),
    ``infeasible_2d_run`` and ``sim_success_2d_infeasible`` (2D-infeasible tools run, when asked),
    ``seconds_per_tool``.
    """
    out: dict = {"methods": {}, "failures": [], "errors": []}
    methods = list(dict.fromkeys(r.entry.method for r in rows))
    for method in methods:
        mrows = [r for r in rows if r.entry.method == method]
        types = sorted({r.entry.scenario for r in mrows}, key=lambda t: SCENARIO_TYPES.index(t)
                       if t in SCENARIO_TYPES else len(SCENARIO_TYPES))
        out["methods"][method] = {t: _cell([r for r in mrows if t == "all" or r.entry.scenario == t])
                                  for t in types + ["all"]}
    for r in rows:
        e, s = r.entry, r.sim
        if s is None or s.success or (not e.feasible_2d and s.reason != ERROR):  # an unreadable sidecar: listed
            continue
        item = {"key": e.key, "method": e.method, "type": e.scenario, "index": e.index, "reason": s.reason,
                "detail": s.detail, "video": s.video}
        out["errors" if s.reason == ERROR else "failures"].append(item)
    stages = sorted({k for r in rows if r.sim is not None for k in r.sim.stats if k.startswith("t_")})
    out["stage_median_s"] = {k: statistics.median([r.sim.stats[k] for r in rows if r.sim and k in r.sim.stats])
                             for k in stages}
    return out


def _cell(rows: list[ImaginedRow]) -> dict:
    feas = [r for r in rows if r.entry.feasible_2d]
    run = [r for r in feas if r.sim is not None]
    errors = sum(r.sim.reason == ERROR for r in run)
    ok = sum(r.sim.success for r in run)
    infeas_run = [r for r in rows if not r.entry.feasible_2d and r.sim is not None and r.sim.reason != ERROR]
    times = [r.sim.stats["total"] for r in rows if r.sim is not None and "total" in r.sim.stats]
    share = ok / len(run) if run else None
    return {
        "imagined": len(rows), "feasible_2d": len(feas), "sim_run": len(run), "validated": len(run) - errors,
        "errors": errors, "sim_success": ok, "share": share, "share_ci95": wilson(ok, len(run)),
        "share_validated": ok / (len(run) - errors) if len(run) > errors else None,
        "success_2d_and_sim": (0.0 if not feas else None if share is None else share * len(feas) / len(rows)),
        "sim_reasons": dict(Counter(r.sim.reason for r in run)),
        "infeasible_2d_run": len(infeas_run), "sim_success_2d_infeasible": sum(r.sim.success for r in infeas_run),
        "unreadable": sum(r.entry.task is None for r in rows),  # sidecars whose verdict is unknown: listed as errors
        "seconds_per_tool": ({"n": len(times), "median": statistics.median(times),
                              "p90": float(np.percentile(times, 90))} if times else {"n": 0}),
    }


def _pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def markdown_imagined(summary: dict, header: str = "", max_listed: int = 100) -> str:
    """The summary as Markdown: the share per method x type with the failure reasons, timings, failures, errors."""
    lines = ["# Imagined tools in the robot check", ""]
    if header:
        lines += [header.rstrip(), ""]
    lines += [("Of the imagined tools the 2D judge accepts (top-down silhouette, `learning.judge`), the share the "
              "JACO arm, holding the tool's CoACD hulls, presses the button with in MuJoCo from the 2D proving "
              "pose (then up to two ranked poses of the same pose set, as in the cross-check). An `error` (a mesh "
              "that cannot be taken in or decomposed) counts as a failure; *of validated* leaves errors out. "
              "*2D and sim*: the share of all imagined tools that pass both checks (Table 1's rate with the robot "
              "as a second judge). *run*: 2D-feasible tools run in sim (fewer than 2D-feasible when a per-type "
              "cap drew a sample). Intervals: 95% Wilson."), "",
              ("| method | type | imagined | 2D-feasible | run | sim success | share | 95% CI | of validated | "
               "2D and sim | sim failures |"), "|---|---|---|---|---|---|---|---|---|---|---|"]
    for method, types in summary["methods"].items():
        for t, c in types.items():
            name = "**all**" if t == "all" else t
            ci = "" if c["share_ci95"] is None else f"{100 * c['share_ci95'][0]:.0f}-{100 * c['share_ci95'][1]:.0f}%"
            fails = ", ".join(f"{k} {v}" for k, v in sorted(c["sim_reasons"].items(), key=lambda kv: -kv[1])
                              if k != "success")
            lines.append(f"| {method} | {name} | {c['imagined']} | {c['feasible_2d']} | {c['sim_run']} | "
                         f"{c['sim_success']} | {_pct(c['share'])} | {ci} | {_pct(c['share_validated'])} | "
                         f"{_pct(c['success_2d_and_sim'])} | {fails} |")
    if any(c["infeasible_2d_run"] for types in summary["methods"].values() for c in types.values()):
        lines += ["", "## 2D-infeasible tools run in sim (pose search)", "", "| method | type | run | sim success |",
                  "|---|---|---|---|"]
        for method, types in summary["methods"].items():
            for t, c in types.items():
                lines.append(f"| {method} | {t} | {c['infeasible_2d_run']} | {c['sim_success_2d_infeasible']} |")
    times = [(m, c["all"]["seconds_per_tool"]) for m, c in summary["methods"].items()]
    if any(s["n"] for _, s in times):
        lines += ["", "## Seconds per tool (intake + CoACD + scene + IK + rollout; every pose tried)", "",
                  "| method | n | median | p90 |", "|---|---|---|---|"]
        lines += [f"| {m} | {s['n']} | {s['median']:.2f} | {s['p90']:.2f} |" for m, s in times if s["n"]]
        if summary.get("stage_median_s"):
            lines += ["", "Median per stage [s]: " + ", ".join(f"{k[2:]} {v:.3f}"
                                                              for k, v in summary["stage_median_s"].items())]
    videos = [(r["key"], r["video"]) for r in summary.get("rows", []) if r.get("video")]
    if videos:
        lines += ["", "## Example rollouts", ""] + [f"- `{k}`: [video]({v})" for k, v in videos]
    for title, key in (("2D-feasible tools the arm failed with", "failures"), ("Errors", "errors")):
        items = summary[key]
        lines += ["", f"## {title}: {len(items)}", ""]
        for d in items[:max_listed]:
            video = f" [video]({d['video']})" if d.get("video") else ""
            lines.append(f"- `{d['key']}` ({d['type']}): {d['reason']}: {d['detail']}{video}")
        if len(items) > max_listed:
            lines.append(f"- ... {len(items) - max_listed} more in {JSON_NAME}")
    return "\n".join(lines) + "\n"


def write_imagined_report(rows: list[ImaginedRow], out_dir: str, meta: dict | None = None) -> dict:
    """Writes ``imagined_sim.json`` (meta, summary, one row per tool) and ``imagined_sim.md``; returns the summary."""
    summary = summarize_imagined(rows)
    meta = meta or {}
    os.makedirs(out_dir, exist_ok=True)
    row_dicts = [_row_dict(r) for r in rows]
    write_rows_json(os.path.join(out_dir, JSON_NAME), {"meta": meta, **summary}, row_dicts)
    write_text(os.path.join(out_dir, MD_NAME), markdown_imagined({**summary, "rows": row_dicts}, header=meta_header(meta)))
    return summary


def _row_dict(r: ImaginedRow) -> dict:
    e = r.entry
    d: dict[str, Any] = {"key": e.key, "method": e.method, "type": e.scenario, "index": e.index,
                         "feasible_2d": e.feasible_2d, "reason_2d": e.reason_2d,
                         "pose_2d": None if e.pose is None else e.pose.to_dict()}
    if r.sim is not None:
        d["sim"] = sim_dict(r.sim)
        d["video"] = r.sim.video
    return d
