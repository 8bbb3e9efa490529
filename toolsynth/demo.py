"""``toolsynth demo``: one task per scenario type, a toolkit judged by the 2D check, a report.

Runs on shipped defaults in well under two minutes on a CPU, with no dataset or training.
Writes ``report.md`` (and ``report.json``) with the figures into ``--out``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.errors import DatasetError
from sim.specs import SCENARIO_TYPES, ToolSpec

#: The demo toolkit: one tool per factor of DESIGN §4 (length, width, shape, orientation).
DEMO_TOOLS: tuple[tuple[str, ToolSpec], ...] = (
    ("short stick", ToolSpec("stick", 0.22, 0.03, 0.02, texture=0)),
    ("long thin stick", ToolSpec("stick", 0.58, 0.02, 0.02, texture=2)),
    ("long wide stick", ToolSpec("stick", 0.58, 0.065, 0.02, texture=4)),
    ("left hook", ToolSpec("hook", 0.55, 0.025, 0.02, 0.24, "left", texture=1)),
    ("right hook", ToolSpec("hook", 0.55, 0.025, 0.02, 0.24, "right", texture=7)),
)


@dataclass(frozen=True)
class DemoConfig:
    """``toolsynth demo`` options.

    Attributes:
      out: directory for the report and its figures.
      seed: seed of the sampled tasks.
    """

    out: Path = Path("toolsynth-demo")
    seed: int = 0


def demo_tasks(seed: int) -> list:
    """One task per type that some but not every demo tool solves (so the check has work to do)."""
    from models.tools import footprint
    from sim.feasibility import check
    from sim.scenarios import sample_task

    rng = np.random.default_rng(seed)
    fps = [footprint(t) for _, t in DEMO_TOOLS]
    tasks = []
    for s in SCENARIO_TYPES:
        for _ in range(200):
            task = sample_task(s, rng)
            n_ok = sum(check(task, fp).feasible for fp in fps)
            if 0 < n_ok < len(fps):
                tasks.append(task)
                break
        else:
            raise DatasetError(f"demo: no {s} task separating the demo tools in 200 draws (seed {seed})")
    return tasks


def run_demo(cfg: DemoConfig) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from models.tools import footprint, tool_mesh
    from sim.dataset.sheet import draw_task
    from sim.feasibility import check
    from sim.render import TaskRenderer, render_tool_views
    from toolsynth.version import code_version

    t0 = time.perf_counter()
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"--out {out}: cannot create the report directory ({exc.strerror or exc})") from exc
    tasks = demo_tasks(cfg.seed)
    renderer = TaskRenderer()
    images = [renderer.render(t) for t in tasks]
    renderer.close()
    verdicts = [[check(t, footprint(tool)) for _, tool in DEMO_TOOLS] for t in tasks]

    fig, axes = plt.subplots(len(tasks), len(DEMO_TOOLS), figsize=(2.0 * len(DEMO_TOOLS), 2.0 * len(tasks)))
    for r, (task, img) in enumerate(zip(tasks, images)):
        for c, (name, tool) in enumerate(DEMO_TOOLS):
            v = verdicts[r][c]
            draw_task(axes[r, c], img, task, tool, v, f"{task.scenario}: {name}\n"
                      f"{'feasible' if v.feasible else 'infeasible'}")
            if not v.feasible:
                axes[r, c].set_xlabel(v.reason[:40], fontsize=5)
    fig.tight_layout()
    fig.savefig(out / "verdicts.png", dpi=100)
    plt.close(fig)

    rgb, _ = render_tool_views(tool_mesh(DEMO_TOOLS[3][1]), DEMO_TOOLS[3][1].texture)
    fig, axes = plt.subplots(1, len(rgb), figsize=(1.1 * len(rgb), 1.3))
    for k, ax in enumerate(axes):
        ax.imshow(rgb[k])
        ax.set_title("top" if k == len(rgb) - 1 else f"view {k}", fontsize=6)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "tool_views.png", dpi=100)
    plt.close(fig)

    rows = []
    for task, vs in zip(tasks, verdicts):
        cells = " | ".join("yes" if v.feasible else "no" for v in vs)
        rows.append(f"| {task.scenario} | {cells} |")
    header = "| type | " + " | ".join(n for n, _ in DEMO_TOOLS) + " |"
    lines = [
        "# toolsynth demo", "",
        f"One task per scenario type (seed {cfg.seed}), each judged with the paper's 2D feasibility check "
        "(appendix A) for a toolkit of five tools. Feasible tools are drawn at the pose that proves it.", "",
        header, "|" + "---|" * (len(DEMO_TOOLS) + 1), *rows, "",
        "![verdicts](verdicts.png)", "", "The left hook in the 12 tool views and from the top:", "",
        "![tool views](tool_views.png)", "",
        f"Code {code_version()}, {time.perf_counter() - t0:.1f} s.", "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    summary = {"tasks": [t.to_dict() for t in tasks], "tools": {n: t.to_dict() for n, t in DEMO_TOOLS},
               "verdicts": [[v.to_dict() for v in vs] for vs in verdicts], "code_version": code_version()}
    (out / "report.json").write_text(json.dumps(summary, indent=2))
    return report
