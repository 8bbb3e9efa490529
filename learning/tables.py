"""Table 1 as Markdown, in the paper's layout, next to the paper's own numbers, and as a figure."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from learning.errors import LearningError
from learning.eval_config import IMAGINATION_METHOD_TABLE
from learning.stats import PairedDifference, Rate
from sim.dataset.store import pyplot, save_figure, write_text
from sim.specs import SCENARIO_TYPES

#: Table 1 of the paper (percent), for comparison.
PAPER = {
    "selection": {"task-unaware": {"A": 88.8, "B": 96.4, "C": 96.4, "D": 96.8, "E": 87.2, "total": 93.1},
                  "task-driven": {"A": 90.8, "B": 97.6, "C": 97.2, "D": 98.4, "E": 87.6, "total": 94.3}},
    "imagination": {"random-walk": {"A": 3.6, "B": 5.6, "C": 23.6, "D": 2.4, "E": 13.6, "total": 9.8},
                    "task-unaware": {"A": 55.6, "B": 42.0, "C": 56.8, "D": 75.2, "E": 88.4, "total": 63.6},
                    "task-driven": {"A": 96.4, "B": 78.8, "C": 76.4, "D": 81.2, "E": 86.4, "total": 83.8}},
}
COLUMNS = (("selection", "task-unaware", "Sel. task-unaware"), ("selection", "task-driven", "Sel. task-driven"),
           *(("imagination", m.name, m.label) for m in sorted(IMAGINATION_METHOD_TABLE, key=lambda m: m.column)))


def _rate(d: dict) -> Rate:
    return Rate(int(d["successes"]), int(d["n"]))


def table1_markdown(results: dict) -> str:
    def first(exp: str) -> dict:  # any method's per-type rates (all share the instances)
        return next(iter(results[exp].values()), {})

    rows = [k for k in SCENARIO_TYPES if k in first("imagination") or k in first("selection")] + ["total"]
    head = "| type | N sel. | N img. | " + " | ".join(c[2] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 3)]
    extreme = False  # a rate of 0 or 100%
    for r in rows:
        n_sel = first("selection").get(r, {}).get("n", 0)
        n_img = first("imagination").get(r, {}).get("n", 0)
        cells = []
        for exp, method, _ in COLUMNS:
            d = results[exp].get(method, {}).get(r)
            cells.append(_rate(d).percent() if d else "n/a" if method not in results[exp] else "–")  # ran, N = 0
            extreme |= bool(d) and int(d["n"]) > 0 and int(d["successes"]) in (0, int(d["n"]))
        name = "**total**" if r == "total" else r
        lines.append(f"| {name} | {n_sel} | {n_img} | " + " | ".join(cells) + " |")
    if extreme:
        lines += ["", ("± 0.0 marks a rate of 0 or 100%, where the normal approximation has no width; it is not "
                       "certainty (for 0 of N the 95% Wilson interval reaches 3.84 / (N + 3.84): 1.5% at N = 250).")]
    lines += [""] + [f"- {m}: σ reached γ in {100 * d['sigma_reached']:.1f}% of instances"
                     + (f", the 2D check stopped {100 * d['verified']:.1f}%" if "verified" in d else "")
                     + f", median {d['median_steps']:.0f} steps{_given_reached(d)}"
                     for m, d in results["imagination"].items() if "sigma_reached" in d]
    lines += _paired_markdown(results.get("paired", []), rows)
    lines += ["", "The paper's Table 1 (percent) for comparison:", "", head.replace("N sel. | N img. | ", ""),
              "|" + "---|" * (len(COLUMNS) + 1)]
    for r in ("A", "B", "C", "D", "E", "total"):
        cells = [f"{PAPER[exp][m][r]:.1f}" if m in PAPER[exp] else "–" for exp, m, _ in COLUMNS]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _paired_markdown(paired: list[dict], rows: list[str]) -> list[str]:
    """Imagination methods compared on the same instances (``learning.stats.paired_difference``)."""
    if not paired:
        return []
    lines = ["", ("Imagination, method against method on the same instances: the difference in points with its 95% "
             "confidence interval (paired normal approximation), and McNemar's exact p on the instances where "
             "they disagree:"), "", "| a − b | " + " | ".join(rows) + " | a only / b only | p |",
             "|" + "---|" * (len(rows) + 3)]
    for d in paired:
        diff = {r: PairedDifference(int(d[r]["a_only"]), int(d[r]["b_only"]), int(d[r]["n"])) for r in rows if r in d}
        cells = [diff[r].percent() if r in diff else "n/a" for r in rows]
        total = diff["total"]
        lines.append(f"| {d['a']} − {d['b']} | " + " | ".join(cells)
                     + f" | {total.a_only} / {total.b_only} | {total.p_value:.2g} |")
    return lines


def _given_reached(d: dict) -> str:
    g = d.get("success_given_reached")
    if not g:
        return ""
    checked = (f"{_rate(g['verified']).percent()} of those the 2D check stopped (N {g['verified']['n']}), "
               if "verified" in g else "")
    return (f"; success {_rate(g['reached']).percent()} of those that reached γ (N {g['reached']['n']}), "
            f"{checked}{_rate(g['not_reached']).percent()} of the rest (N {g['not_reached']['n']})")


def _region_phrase(cfg: dict) -> str:
    if not cfg.get("latent_region"):
        return ""
    space = " in whitened principal coordinates" if cfg.get("latent_space") == "principal" else ""
    return f", latent region {cfg['latent_region']}{space} (an extension)"


def _verify_phrase(cfg: dict) -> str:
    every, margin = cfg.get("verify_every"), cfg.get("verify_margin")
    grown = f" with every obstacle grown by {1000 * margin:g} mm" if margin else ""
    steps = "step" if every == 1 else f"{every} steps"
    return (f" or once the 2D check, run every {steps}{grown}, accepts the decoded tool (an extension)"
            if every else "")


def _steps_phrase(cfg: dict) -> str:
    """How the methods run move z_T: the gradient methods by the optimiser, the random walk by draws."""
    methods = [m for m in IMAGINATION_METHOD_TABLE if m.name in cfg.get("methods", [m.name for m in IMAGINATION_METHOD_TABLE])]
    optimizer, phrases = cfg.get("optimizer", "sgd"), []
    if any(m.step == "gradient" for m in methods):
        phrases.append(f"{optimizer} steps on σ's gradient")
    if any(m.step == "random-walk" for m in methods):
        phrases.append("the random walk's Gaussian draws scaled per dimension by "
                       + (f"{optimizer}'s step (an extension)" if cfg.get("random_walk_scale") == "matched"
                          else "lr |∂L/∂z_T|"))
    return " and ".join(phrases) or "no learned method"


def write_table1(results: dict, path: Path) -> None:
    cfg = results["config"]
    t = results.get("timings", {})
    imagination = (f"Imagination on {cfg.get('imagination_split', 'test-imagination')}: {_steps_phrase(cfg)}, "
                   f"lr {cfg['lr']}, up to {cfg['max_steps']} steps, stop at σ ≥ {cfg['threshold']}"
                   + _verify_phrase(cfg) + _region_phrase(cfg)
                   + "; imagined meshes judged by the 2D check on their "
                   "top-down silhouette" if cfg.get("imagination", True) else "Imagination not run")
    mirror = "; selection scores each tool on the pair and on its mirror image (an extension)"
    text = ["# Table 1: tool selection and tool imagination", "",
            "Success in percent, mean ± 95% confidence interval (normal approximation, as the paper). "
            + imagination + (mirror if cfg.get("selection_mirror") else "") + "; n/a = not run, – = no instances of the type.", "",
            table1_markdown(results), "",
            "Checkpoints: " + ", ".join(f"{k} step {v['step']} ({v['path']}"
                                        + (f" with the σ ensemble {v['sigmas']}, an extension" if "sigmas" in v else "")
                                        + ")"
                                        for k, v in results["checkpoints"].items()),
            f"Evaluation wall time {t.get('total_s', float('nan')):.0f} s"
            + (f", resumed: {', '.join(results['resumed'])} came from the stopped run before"
               if results.get("resumed") else "") + ".", ""]
    write_text(path, "\n".join(text))


@dataclass(frozen=True)
class Bar:
    """One bar of the Table 1 figure: a method's rate on one type (or the total), in percent."""

    experiment: str
    method: str
    row: str
    percent: float
    ci95: float
    paper: float | None


def table1_bars(results: dict) -> list[Bar]:
    """The bars of ``draw_table1``, in ``COLUMNS`` order, for the methods ``results`` holds: each
    type's rate and 95% interval, and the paper's rate where the paper has one."""
    bars = []
    for exp, method, _ in COLUMNS:
        rates = results.get(exp, {}).get(method)
        if not rates:
            continue
        for row in (*SCENARIO_TYPES, "total"):
            if row in rates and rates[row]["n"]:
                bars.append(Bar(exp, method, row, 100 * rates[row]["mean"], 100 * rates[row]["ci95"],
                                PAPER[exp].get(method, {}).get(row)))
    return bars


#: a colour per method, the same in both panels
METHOD_COLOURS = {m.name: m.colour for m in IMAGINATION_METHOD_TABLE}


def draw_table1(results: dict, path: Path) -> Path:
    """Table 1 as a figure: per experiment, a group of bars per type and the total, one bar per
    method with its 95% interval, and the paper's rate as a black tick on the bar."""
    bars = table1_bars(results)
    panels = [exp for exp in ("selection", "imagination") if any(b.experiment == exp for b in bars)]
    if not panels:
        raise LearningError("draw_table1: the results hold no selection or imagination rates")
    plt = pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.5, 2.8 * len(panels)), squeeze=False)
    for ax, exp in zip(axes[:, 0], panels):
        mine = [b for b in bars if b.experiment == exp]
        methods = list(dict.fromkeys(b.method for b in mine))
        rows = list(dict.fromkeys(b.row for b in mine))
        width, ticked = 0.8 / len(methods), False
        for k, method in enumerate(methods):
            at = {b.row: b for b in mine if b.method == method}
            xs = [rows.index(r) + (k - (len(methods) - 1) / 2) * width for r in at]
            ax.bar(xs, [b.percent for b in at.values()], width, yerr=[b.ci95 for b in at.values()],
                   color=METHOD_COLOURS.get(method, "k"), capsize=2, error_kw={"linewidth": 0.8}, label=method)
            paper = [(x, b.paper) for x, b in zip(xs, at.values()) if b.paper is not None]
            if paper:
                xs_p, ys_p = zip(*paper)
                ax.hlines(ys_p, [x - width / 2 for x in xs_p], [x + width / 2 for x in xs_p], color="k",
                          linewidth=1.6, label="_paper" if ticked else "paper")
                ticked = True
        ax.set_xticks(range(len(rows)), rows)
        ax.set_ylim(0, 105)
        ax.set_ylabel(f"{exp} success (%)")
        ax.legend(fontsize=7, ncol=len(methods) + 1, loc="lower left", bbox_to_anchor=(0, 1.0), frameon=False)
    fig.suptitle("Table 1: bars measured here (95% interval), black ticks the paper", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
