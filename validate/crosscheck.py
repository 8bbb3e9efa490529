"""2D-vs-sim cross-check: the confusion matrix of the paper's 2D verdict against the robot's verdict, per type.

Rows come from a batch (``validate.batch``) over generated task-tool pairs whose 2D verdicts are
known; ``summarize`` counts them, groups the disagreements into categories (direction and sim
reason) and lists each, and ``write_report`` stores ``crosscheck.json`` and ``crosscheck.md``.
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.dataset.store import write_text
from validate.report import meta_header, sim_dict, write_rows_json
from validate.verdict import ERROR, SimVerdict

#: Confusion-matrix cells: (2D feasible, sim success) -> name.
#: Per-row numbers [m] (``CrossRow.extra``) whose range is reported per disagreement category: how far
#: the tool reaches behind y_b at the sim's pose, and the 2D proving pose's obstacle clearance.
RANGED = ("behind_sim", "clearance_2d")
CELLS = {(True, True): "both", (True, False): "only_2d", (False, True): "only_sim", (False, False): "neither"}


@dataclass(frozen=True)
class CrossRow:
    """One pair: its key, scenario type, the 2D verdict and the sim verdict.

    ``kind`` (stick or hook), ``reason_2d`` and ``extra`` (e.g. the task and tool specs) only feed the report.
    """

    key: str
    scenario: str
    feasible_2d: bool
    sim: SimVerdict
    kind: str = ""
    reason_2d: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def category(row: CrossRow) -> str:
    """The disagreement category of a row: the direction and the sim's reason."""
    return ("2D feasible, sim " + row.sim.reason) if row.feasible_2d else "2D infeasible, sim success"


def summarize(rows: list[CrossRow]) -> dict:
    """Per type and overall: the 2x2 confusion matrix (errors apart), agreement, reasons, timings, disagreements.

    Matrix keys: ``both`` (2D feasible, sim success), ``only_2d`` (2D feasible, sim failure),
    ``only_sim`` (2D infeasible, sim success), ``neither``.
    """
    out: dict = {"types": {}, "categories": {}, "disagreements": []}
    for scenario in sorted({r.scenario for r in rows}) + ["all"]:
        sel = [r for r in rows if scenario == "all" or r.scenario == scenario]
        judged = [r for r in sel if r.sim.reason != ERROR]
        m = Counter(CELLS[(r.feasible_2d, r.sim.success)] for r in judged)
        agree = m["both"] + m["neither"]
        out["types"][scenario] = {
            "pairs": len(sel), "errors": len(sel) - len(judged), **{k: m[k] for k in CELLS.values()},
            "agreement": agree / len(judged) if judged else float("nan"),
            "sim_reasons_when_2d_feasible": dict(Counter(r.sim.reason for r in judged if r.feasible_2d)),
            "sim_reasons_when_2d_infeasible": dict(Counter(r.sim.reason for r in judged if not r.feasible_2d)),
            "seconds_per_tool": _timing([r.sim.stats["total"] for r in sel if "total" in r.sim.stats]),
        }
    stages = sorted({k for r in rows for k in r.sim.stats if k.startswith("t_")})
    out["stage_median_s"] = {k: statistics.median([r.sim.stats[k] for r in rows if k in r.sim.stats])
                             for k in stages}
    for r in rows:
        if r.sim.reason != ERROR and r.feasible_2d != r.sim.success:
            cat = category(r)
            c = out["categories"].setdefault(cat, {"count": 0, "types": Counter(), "kinds": Counter(),
                                                   **{f"{k}_range": None for k in RANGED}})
            c["count"] += 1
            for k in RANGED:
                b = r.extra.get(k)
                if b is not None:
                    lo, hi = c[f"{k}_range"] or (b, b)
                    c[f"{k}_range"] = (min(lo, b), max(hi, b))
            c["types"][r.scenario] += 1
            c["kinds"][r.kind or "?"] += 1
            out["disagreements"].append({
                "key": r.key, "type": r.scenario, "kind": r.kind, "feasible_2d": r.feasible_2d,
                "reason_2d": r.reason_2d, "category": cat, "sim_reason": r.sim.reason, "detail": r.sim.detail,
                "grasp_setback": r.sim.stats.get("grasp_setback"), "video": r.sim.video, **r.extra})
    for c in out["categories"].values():
        c["types"], c["kinds"] = dict(sorted(c["types"].items())), dict(sorted(c["kinds"].items()))
    out["errors"] = [{"key": r.key, "type": r.scenario, "detail": r.sim.detail} for r in rows
                     if r.sim.reason == ERROR]
    return out


def _timing(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0}
    return {"n": len(xs), "median": statistics.median(xs), "p90": float(np.percentile(xs, 90)), "max": max(xs)}


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:.1f}%"


def markdown(summary: dict, title: str = "2D check vs robot-in-the-loop check", header: str = "",
             max_listed: int = 200) -> str:
    """The summary as Markdown: matrix per type, reasons, timings, disagreement categories and list."""
    types = summary["types"]
    lines = [f"# {title}", ""]
    if header:
        lines += [header.rstrip(), ""]
    lines += ["## Confusion matrix per type", "",
              ("Rows: 2D verdict; columns: sim verdict. Agreement = (2D+sim+ plus 2D-sim-) / judged pairs "
               "(errors excluded)."), "",
              "| type | pairs | errors | 2D+ sim+ | 2D+ sim- | 2D- sim+ | 2D- sim- | agreement |",
              "|---|---|---|---|---|---|---|---|"]
    for scenario, t in types.items():
        name = "**all**" if scenario == "all" else scenario
        lines.append(f"| {name} | {t['pairs']} | {t['errors']} | {t['both']} | {t['only_2d']} | {t['only_sim']} | "
                     f"{t['neither']} | {_pct(t['agreement'])} |")
    reasons = sorted({k for t in types.values() for d in ("sim_reasons_when_2d_feasible",
                                                         "sim_reasons_when_2d_infeasible") for k in t[d]})
    lines += ["", "## Sim reasons", "", "| type | 2D | " + " | ".join(reasons) + " |",
              "|---|---|" + "---|" * len(reasons)]
    for scenario, t in types.items():
        for label, key in (("feasible", "sim_reasons_when_2d_feasible"), ("infeasible", "sim_reasons_when_2d_infeasible")):
            lines.append(f"| {scenario} | {label} | " + " | ".join(str(t[key].get(r, 0)) for r in reasons) + " |")
    lines += ["", "## Seconds per tool (CoACD + scene + IK + rollout; every pose tried)", "",
              "| type | n | median | p90 | max |", "|---|---|---|---|---|"]
    for scenario, t in types.items():
        s = t["seconds_per_tool"]
        if s["n"]:
            lines.append(f"| {scenario} | {s['n']} | {s['median']:.2f} | {s['p90']:.2f} | {s['max']:.2f} |")
    if summary.get("stage_median_s"):
        lines += ["", "Median per stage [s]: " + ", ".join(f"{k[2:]} {v:.3f}"
                                                          for k, v in summary["stage_median_s"].items())]
    lines += ["", f"## Disagreements: {len(summary['disagreements'])}", ""]
    if summary["categories"]:
        lines += [("| category | count | by type | by tool | tool behind y_b at the sim's pose [mm] | "
                   "2D obstacle clearance [mm] |"), "|---|---|---|---|---|---|"]
        for cat, c in sorted(summary["categories"].items(), key=lambda kv: -kv[1]["count"]):
            rng = ["" if c.get(f"{k}_range") is None else
                   f"{1000 * c[f'{k}_range'][0]:.1f} to {1000 * c[f'{k}_range'][1]:.1f}" for k in RANGED]
            lines.append(f"| {cat} | {c['count']} | " + ", ".join(f"{k} {v}" for k, v in c["types"].items()) +
                         " | " + ", ".join(f"{k} {v}" for k, v in c["kinds"].items()) + f" | {rng[0]} | {rng[1]} |")
        lines.append("")
    for d in summary["disagreements"][:max_listed]:
        video = f" [video]({d['video']})" if d.get("video") else ""
        behind = "" if d.get("behind_sim") is None else f"; reaches {1000 * d['behind_sim']:.0f} mm behind y_b"
        setback = "" if d.get("grasp_setback") is None else f", grasp {1000 * d['grasp_setback']:.0f} mm behind"
        if d.get("clearance_2d") is not None:
            setback += f", 2D obstacle clearance {1000 * d['clearance_2d']:.1f} mm"
        lines.append(f"- `{d['key']}` ({d['type']}, {d['kind'] or 'tool'}{behind}{setback}): 2D "
                     f"{'feasible' if d['feasible_2d'] else 'infeasible (' + (d['reason_2d'] or '?') + ')'}; "
                     f"sim {d['sim_reason']}: {d['detail']}{video}")
    if len(summary["disagreements"]) > max_listed:
        lines.append(f"- ... {len(summary['disagreements']) - max_listed} more in crosscheck.json")
    if summary.get("errors"):
        lines += ["", f"## Errors: {len(summary['errors'])}", ""]
        lines += [f"- `{e['key']}` ({e['type']}): {e['detail']}" for e in summary["errors"][:max_listed]]
    return "\n".join(lines) + "\n"


def write_report(rows: list[CrossRow], out_dir: str, meta: dict | None = None, notes: str = "") -> dict:
    """Writes ``crosscheck.json`` (meta, summary and rows) and ``crosscheck.md``; returns the summary.

    ``meta`` (the command, the dataset, the config) heads both files; ``notes`` (Markdown, e.g. the
    analysis of the disagreement categories) is appended to ``crosscheck.md``.
    """
    summary = summarize(rows)
    os.makedirs(out_dir, exist_ok=True)
    meta = meta or {}
    write_rows_json(os.path.join(out_dir, "crosscheck.json"), {"meta": meta, **summary}, [_row_dict(r) for r in rows])
    write_text(os.path.join(out_dir, "crosscheck.md"),
               markdown(summary, header=meta_header(meta)) + ("\n" + notes.rstrip() + "\n" if notes else ""))
    return summary


def _row_dict(r: CrossRow) -> dict:
    return {"key": r.key, "type": r.scenario, "kind": r.kind, "feasible_2d": r.feasible_2d, "reason_2d": r.reason_2d,
            "sim": sim_dict(r.sim), "extra": r.extra}


def load_report(out_dir: str) -> tuple[list[CrossRow], dict]:
    """The rows and meta of a written ``crosscheck.json`` (to rewrite the report, e.g. with new notes)."""
    with open(os.path.join(out_dir, "crosscheck.json")) as fh:
        data = json.load(fh)
    rows = [CrossRow(r["key"], r["type"], r["feasible_2d"], SimVerdict.from_dict(r["sim"]), r.get("kind", ""),
                     r.get("reason_2d", ""), r.get("extra", {})) for r in data["rows"]]
    return rows, data.get("meta", {})


def min_behind_sweep(rows: list[CrossRow], values: tuple[float, ...]) -> dict[float, dict[str, float]]:
    """Agreement if the 2D check asked for ``min_behind`` [m] = each of ``values`` instead, sim verdicts kept.

    A diagnostic for the 2D check's one robot-specific constant (``sim.feasibility.CheckConfig``):
    rows need ``extra["task"]`` and ``extra["tool"]`` (as ``validate.crossrun`` writes them). A
    smaller value only adds 2D-feasible poses, so the sim verdicts (from the 2D pose or the
    search) stay valid for every pair.
    """
    import dataclasses

    from models.tools import footprint
    from sim.feasibility import CheckConfig, check
    from sim.specs import TaskSpec, ToolSpec

    judged = [r for r in rows if r.sim.reason != ERROR and "task" in r.extra and "tool" in r.extra]
    geo = [(TaskSpec.from_dict(r.extra["task"]), footprint(ToolSpec.from_dict(r.extra["tool"]))) for r in judged]
    out = {}
    for value in values:
        cfg = dataclasses.replace(CheckConfig(), min_behind=value)
        labels = [check(task, fp, cfg).feasible for task, fp in geo]
        per_type: dict[str, list[bool]] = {}
        for r, label in zip(judged, labels):
            per_type.setdefault(r.scenario, []).append(label == r.sim.success)
        out[value] = {"all": sum(sum(v) for v in per_type.values()) / max(len(judged), 1),
                      **{t: sum(v) / len(v) for t, v in sorted(per_type.items())}}
    return out
