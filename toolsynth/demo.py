"""``toolsynth demo``: one task per scenario type, a toolkit judged by the 2D check, a report.

Runs on shipped defaults in well under two minutes on a CPU, with no dataset or training.
Writes ``report.md`` (and ``report.json``) with the figures into ``--out``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.dataset.store import atomic_path, pyplot, save_figure, write_text
from sim.errors import DatasetError, SpecError
from sim.specs import SCENARIO_TYPES, ToolSpec

log = logging.getLogger(__name__)

#: The demo toolkit: one tool per factor of DESIGN §4 (length, width, shape, orientation).
DEMO_TOOLS: tuple[tuple[str, ToolSpec], ...] = (
    ("short stick", ToolSpec("stick", 0.22, 0.03, 0.02, texture=0)),
    ("long thin stick", ToolSpec("stick", 0.58, 0.02, 0.02, texture=2)),
    ("long wide stick", ToolSpec("stick", 0.58, 0.065, 0.02, texture=4)),
    ("left hook", ToolSpec("hook", 0.55, 0.025, 0.02, 0.24, "left", texture=1)),
    ("right hook", ToolSpec("hook", 0.55, 0.025, 0.02, 0.24, "right", texture=7)),
)


#: Shipped checkpoints (``assets/checkpoints/README.md`` is their model card).
CHECKPOINTS = Path(__file__).resolve().parent.parent / "assets" / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINTS / "task-driven-hardened.pt"


@dataclass(frozen=True)
class DemoConfig:
    """``toolsynth demo`` options.

    Attributes:
      out: directory for the report and its figures.
      seed: seed of the sampled tasks.
      checkpoint: task-driven checkpoint used to imagine tools (imagination is skipped if the
        default file is absent; a path given must exist).
        The default is the shipped hardened σ (``toolsynth harden``), which imagines in the
        principal coordinates stored with it; a checkpoint without them (the paper-protocol
        ``task-driven.pt``) imagines on z_T with the paper's lr.
      max_steps: imagination step budget (paper §4: 10,000).
      sigmas: a σ ensemble file built for the checkpoint (``toolsynth ensemble``; the default
        checkpoint's is assets/checkpoints/task-driven-hardened-sigmas.pt): imagination then
        stops only when all its σ reach 0.997 (an extension). Without it, the checkpoint's σ alone.
    """

    out: Path = Path("toolsynth-demo")
    seed: int = 0
    checkpoint: Path = DEFAULT_CHECKPOINT
    max_steps: int = 10_000
    sigmas: Path | None = None

    def __post_init__(self) -> None:
        if self.max_steps < 0:
            raise SpecError(f"--max-steps must be >= 0, got {self.max_steps}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise SpecError(f"--seed must be an int >= 0, got {self.seed!r}")
        # only the shipped default may be absent (a checkout without assets): a path given must exist
        if Path(self.checkpoint) != DEFAULT_CHECKPOINT and not Path(self.checkpoint).is_file():
            raise SpecError(f"--checkpoint {self.checkpoint}: no such file")


def load_imagination_model(cfg: DemoConfig):
    """(model, checkpoint, the σ of ``cfg.sigmas`` or None) of ``cfg.checkpoint``, or None when the
    default checkpoint is absent: read before the demo writes anything, so a wrong file leaves no
    half report."""
    from learning.checkpoint import load_variant
    from learning.ensemble import load_sigmas

    if not Path(cfg.checkpoint).exists():
        return None
    model, ck = load_variant(cfg.checkpoint)
    return model, ck, None if cfg.sigmas is None else load_sigmas(cfg.sigmas, model)


def imagine_for_tasks(cfg: DemoConfig, loaded, tasks: list, images: list, warm: list[ToolSpec],
                      out: Path) -> list[dict]:
    """Imagines one tool per task from its warm-start tool with the loaded (model, checkpoint, σ)
    (``load_imagination_model``; task-driven by default)."""
    import trimesh

    from learning.figures import draw_evolution, draw_trajectories, video_steps
    from learning.judge import judge_mesh
    from learning.latent import imagine_from_images
    from models.tools import tool_mesh
    from sim.render import render_tool_views
    from toolsynth.evolution import write_evolution_video

    model, ck, sigmas = loaded
    views = [render_tool_views(tool_mesh(tool), tool.texture) for tool in warm]
    run = imagine_from_images(model, ck, np.stack([r[0] for r, _ in views]), np.stack([s[0] for _, s in views]),
                              np.stack(images), sigmas, max_steps=cfg.max_steps,
                              snapshots=video_steps(cfg.max_steps))
    res, verts, faces, template = run.result, run.final, run.faces, run.template
    draw_evolution(model, tasks, images, res, out / "evolution.png", n=len(tasks), title=ck.stage)
    draw_trajectories(res, [t.scenario for t in tasks], out / "sigma.png", run.config.threshold,
                      title="σ during imagination")
    results = []
    for k, task in enumerate(tasks):
        verdict, _ = judge_mesh(task, verts[k], faces, template)
        path = out / f"imagined_{task.scenario}.obj"
        with atomic_path(path) as tmp:
            trimesh.Trimesh(verts[k], faces, process=False).export(tmp)
        video = write_evolution_video(model, task, images[k], res, out / f"evolution_{task.scenario}.mp4", k=k)
        results.append({"scenario": task.scenario, "steps": int(res.steps[k]), "sigma": float(res.prob[k]),
                        "verdict": verdict.to_dict(), "mesh": path.name, "video": video.name, "vertices": verts[k],
                        "lr": run.config.lr, "space": run.space, "sigmas": run.sigmas, "variant": ck.stage,
                        "threshold": run.config.threshold, "reached": bool(res.reached[k])})
    return results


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


def warm_starts(verdicts: list) -> list[int]:
    """Per task, the index in ``DEMO_TOOLS`` of its first infeasible toolkit tool, which imagination
    starts from (``demo_tasks`` leaves every task one)."""
    return [next(c for c, v in enumerate(vs) if not v.feasible) for vs in verdicts]


def validate_in_sim(tasks: list, verdicts: list, imagined: list[dict], out: Path) -> list[dict]:
    """Sim verdicts of each task's first feasible toolkit tool and of the 2D-feasible imagined tools;
    rollout videos of the first toolkit tool (``validate/rollout.mp4``) and of every imagined tool,
    whose last frames make ``robot_check.png``."""
    import trimesh

    from models.tools import tool_mesh
    from sim.specs import Verdict
    from validate import demo_validate
    from validate.video import last_frame_sheet

    items, names, videos, of_imagined = [], [], {}, []
    for task, vs in zip(tasks, verdicts):
        c = next((c for c, v in enumerate(vs) if v.feasible), None)
        if c is not None:
            tool = DEMO_TOOLS[c][1]
            if not videos:  # the first toolkit tool's
                videos[len(items)] = "rollout.mp4"
            items.append((task, tool_mesh(tool), vs[c].pose))
            names.append((task.scenario, DEMO_TOOLS[c][0]))
    for task, r in zip(tasks, imagined):
        v = Verdict.from_dict(r["verdict"])
        if v.feasible:
            of_imagined.append(len(items))
            videos[len(items)] = f"rollout_imagined_{task.scenario}.mp4"
            items.append((task, trimesh.load(out / r["mesh"], force="mesh", process=False), v.pose))
            names.append((task.scenario, f"imagined ({r['mesh']})"))
    for old in [out / "robot_check.png", *(out / "validate").glob("rollout*.mp4")]:
        old.unlink(missing_ok=True)  # not an earlier run's
    if not items:
        return []
    sim = demo_validate(items, str(out / "validate"), videos=videos)
    written = {k: f"validate/{name}" for k, name in videos.items() if sim[k].video}  # none for an error verdict
    shown = [k for k in of_imagined if k in written]
    if shown:
        last_frame_sheet([str(out / written[k]) for k in shown], [f"type {names[k][0]}, imagined tool" for k in shown],
                         str(out / "robot_check.png"))
    return [{"scenario": s, "tool": n, "success": v.success, "reason": v.reason, "detail": v.detail,
             "video": written.get(k)} for k, ((s, n), v) in enumerate(zip(names, sim))]


def run_demo(cfg: DemoConfig) -> Path:
    """Writes the demo's figures, meshes, ``report.md`` and ``report.json`` into ``cfg.out``."""
    from learning.checkpoint import write_json
    from models.tools import footprint
    from sim.feasibility import check
    from sim.render import TaskRenderer
    from toolsynth.version import code_version

    t0 = time.perf_counter()
    loaded = load_imagination_model(cfg)
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"--out {out}: cannot create the report directory ({exc.strerror or exc})") from exc
    for name in ("report.md", "report.json"):  # an earlier run's: written again last, once all they link is new
        (out / name).unlink(missing_ok=True)
    tasks = demo_tasks(cfg.seed)
    renderer = TaskRenderer()
    images = [renderer.render(t) for t in tasks]
    renderer.close()
    verdicts = [[check(t, footprint(tool)) for _, tool in DEMO_TOOLS] for t in tasks]
    log.info("2D check: %d of the %d (task, toolkit tool) pairs are feasible", sum(v.feasible for vs in verdicts
             for v in vs), len(tasks) * len(DEMO_TOOLS))
    draw_figures(tasks, images, verdicts, out)

    imagined: list[dict] = []
    warm_names: list[str] = []
    if loaded is not None:
        warm_idx = warm_starts(verdicts)
        warm_names = [DEMO_TOOLS[c][0] for c in warm_idx]
        log.info("imagining a tool for each of the %d tasks from its first infeasible toolkit tool with %s",
                 len(tasks), Path(cfg.checkpoint).name)
        imagined = imagine_for_tasks(cfg, loaded, tasks, images, [DEMO_TOOLS[c][1] for c in warm_idx], out)
    else:
        log.warning("no checkpoint at %s: imagination skipped", cfg.checkpoint)

    log.info("robot check: the JACO arm tries each task's first feasible toolkit tool and the 2D-feasible "
             "imagined tools")
    sim_rows = validate_in_sim(tasks, verdicts, imagined, out)
    lines = report_lines(cfg, tasks, verdicts, warm_names, imagined, sim_rows, out)
    lines += [f"Made by toolsynth {code_version()} (`toolsynth --version`) in {time.perf_counter() - t0:.1f} s.", ""]
    report = out / "report.md"
    write_text(report, "\n".join(lines))
    summary = {"tasks": [t.to_dict() for t in tasks], "tools": {n: t.to_dict() for n, t in DEMO_TOOLS},
               "verdicts": [[v.to_dict() for v in vs] for vs in verdicts], "code_version": code_version(),
               "imagined": [{k: v for k, v in r.items() if k != "vertices"} for r in imagined], "sim": sim_rows}
    write_json(out / "report.json", summary)
    return report


def summary_text(report: dict) -> str:
    """A few lines for the terminal from ``report.json``'s content: per type, the imagined tool's
    steps, σ and 2D verdict and the robot's verdicts; then the counts."""
    robot: dict[str, list[str]] = {}
    for r in report["sim"]:
        tool = "imagined" if r["tool"].startswith("imagined") else r["tool"]
        robot.setdefault(r["scenario"], []).append(f"{tool}: {'pressed' if r['success'] else r['reason']}")
    lines = [f"{'type':<5}{'imagined: steps':>16}{'σ':>8}  {'2D check':<12}robot check"]
    imagined = {r["scenario"]: r for r in report["imagined"]}
    for task in report["tasks"]:
        t, r = task["scenario"], imagined.get(task["scenario"])
        cells = (f"{r['steps']:>16}{r['sigma']:>8.3f}  {'feasible' if r['verdict']['feasible'] else 'infeasible':<12}"
                 if r else f"{'-':>16}{'-':>8}  {'-':<12}")
        lines.append(f"{t:<5}{cells}{'; '.join(robot.get(t, ['not tried']))}")
    ok = sum(r["success"] for r in report["sim"])
    lines.append(f"robot check: {ok} of {len(report['sim'])} tools pressed the button")
    return "\n".join(lines)


def draw_figures(tasks: list, images: list, verdicts: list, out: Path) -> None:
    """``verdicts.png`` (every toolkit tool on every task, at its proving pose when feasible) and
    ``tool_views.png`` (the left hook in the 12 tool views and from the top)."""
    from models.tools import tool_mesh
    from sim.dataset.sheet import draw_task
    from sim.render import render_tool_views

    plt = pyplot()
    fig, axes = plt.subplots(len(tasks), len(DEMO_TOOLS), figsize=(2.0 * len(DEMO_TOOLS), 2.0 * len(tasks)))
    for r, (task, img) in enumerate(zip(tasks, images)):
        for c, (name, tool) in enumerate(DEMO_TOOLS):
            v = verdicts[r][c]
            draw_task(axes[r, c], img, task, tool, v, f"{task.scenario}: {name}\n"
                      f"{'feasible' if v.feasible else 'infeasible'}")
            if not v.feasible:
                axes[r, c].set_xlabel(v.reason[:40], fontsize=5)
    fig.tight_layout()
    save_figure(fig, out / "verdicts.png", dpi=100)

    rgb, _ = render_tool_views(tool_mesh(DEMO_TOOLS[3][1]), DEMO_TOOLS[3][1].texture)
    fig, axes = plt.subplots(1, len(rgb), figsize=(1.1 * len(rgb), 1.3))
    for k, ax in enumerate(axes):
        ax.imshow(rgb[k])
        ax.set_title("top" if k == len(rgb) - 1 else f"view {k}", fontsize=6)
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, out / "tool_views.png", dpi=100)


def report_lines(cfg: DemoConfig, tasks: list, verdicts: list, warm_names: list[str], imagined: list[dict],
                 sim_rows: list[dict], out: Path) -> list[str]:
    """``report.md``'s Markdown: the toolkit's 2D verdicts, the imagined tools, the robot check."""
    rows = []
    for task, vs in zip(tasks, verdicts):
        cells = " | ".join("yes" if v.feasible else "no" for v in vs)
        rows.append(f"| {task.scenario} | {cells} |")
    header = "| type | " + " | ".join(n for n, _ in DEMO_TOOLS) + " |"
    lines = [
        "# toolsynth demo", "",
        (f"One task per scenario type (seed {cfg.seed}), each judged with the paper's 2D feasibility check "
        "(appendix A) for a toolkit of five tools. Feasible tools are drawn at the pose that proves it."), "",
        header, "|" + "---|" * (len(DEMO_TOOLS) + 1), *rows, "",
        "![verdicts](verdicts.png)", "", "The left hook in the 12 tool views and from the top:", "",
        "![tool views](tool_views.png)", "",
    ]
    if imagined:
        how = (f"on z_T (Adam, lr {imagined[0]['lr']}" if imagined[0]["space"] == "z_T" else
               f"on the whitened principal coordinates stored with the hardened σ (an extension; Adam, lr "
               f"{imagined[0]['lr']}")
        k = imagined[0]["sigmas"]
        ensemble = (f" for all {k} σ of {Path(cfg.sigmas).name}, following the least convinced"
                    if k > 1 else "")
        lines += ["## Imagined tools", "",
                  (f"From each task's first infeasible toolkit tool, the {imagined[0]['variant']} model "
                  f"({cfg.checkpoint.name}) imagines a tool by activation maximisation {how}, up to "
                  f"{cfg.max_steps} steps, stop at σ ≥ {imagined[0]['threshold']}{ensemble}); the decoded mesh is "
                  "judged by the 2D check on its top-down silhouette. γ only stops the search: the verdict is "
                  "the 2D check's, so a tool whose σ stayed below γ may still pass it."), "",
                  "| type | warm start | steps | σ | 2D verdict | mesh | evolution |", "|---|---|---|---|---|---|---|"]
        for name, r in zip(warm_names, imagined):
            v = r["verdict"]
            sigma = f"{r['sigma']:.4f}" + ("" if r["reached"] else f" (below {r['threshold']}: the step budget ran out)")
            lines.append(f"| {r['scenario']} | {name} | {r['steps']} | {sigma} | "
                         f"{'feasible' if v['feasible'] else 'infeasible: ' + v['reason']} | "
                         f"[{r['mesh']}]({r['mesh']}) | [{r['video']}]({r['video']}) |")
        lines += ["", "![evolution](evolution.png)", "", "![sigma](sigma.png)", ""]
    else:
        lines += [f"No checkpoint at {cfg.checkpoint}: imagination skipped.", ""]
    lines += ["## Robot check", "",
              ("Each task's first 2D-feasible toolkit tool, and each 2D-feasible imagined tool, decomposed with "
              "coacd and held by the JACO arm (mink IK), lowered onto the button in a MuJoCo rollout. Filmed, to "
              "keep the demo short: the first toolkit tool's rollout and every imagined tool's."), "",
              "| type | tool | sim verdict | detail |", "|---|---|---|---|"]
    for r in sim_rows:
        video = f" [video]({r['video']})" if r.get("video") else ""
        lines.append(f"| {r['scenario']} | {r['tool']} | {r['reason']}{video} | {r['detail'][:80]} |")
    if (out / "robot_check.png").exists():
        lines += ["", "The imagined tools at the end of their rollouts:", "", "![robot check](robot_check.png)", ""]
    return lines
