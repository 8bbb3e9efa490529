"""Figures of the imagination experiment: σ trajectories and tool-evolution strips over the task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from sim.dataset.store import pyplot, save_figure

TYPE_COLOURS = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red", "E": "tab:purple"}


def draw_trajectories(res, types: list[str], path: Path, threshold: float, title: str = "") -> Path:
    """σ's success probability against the step, one line per instance, coloured by type, and the
    threshold the imagination stopped at."""
    plt = pyplot()
    traj = res.trajectory.numpy()  # (T, B)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = np.arange(traj.shape[0]) + 1
    few = traj.shape[1] <= 10  # a few instances (toolsynth imagine, the demo) are drawn solid
    for b in range(traj.shape[1]):
        last = int(res.steps[b]) + 1
        ax.plot(steps[:last], traj[:last, b], color=TYPE_COLOURS.get(types[b], "k"), alpha=0.9 if few else 0.25,
                linewidth=1.5 if few else 0.6)
    for t, c in TYPE_COLOURS.items():
        if t in types:
            ax.plot([], [], color=c, label=t)
    ax.axhline(threshold, color="k", linestyle=":", linewidth=0.8, label=f"γ = {threshold:g}")
    ax.set_xscale("log")
    ax.set_xlabel("step + 1")
    ax.set_ylabel("σ success probability")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def _fallback_pose(task, poly):
    """Where to draw an infeasible tool: its top-most point on the target, upright."""
    from sim.specs import Pose

    coords = shapely.get_coordinates(poly)
    top = coords[np.argmax(coords[:, 1])]
    x, y = float(top[0]), float(top[1])
    return Pose(task.target[0] - x, task.target[1] - y, 0.0, (x, y))


def placed_tool(model, task, z, obstacles=None) -> tuple:
    """Decodes ``z`` (1, D) and judges the mesh on ``task``. Returns (verdict, its top-down
    silhouette placed at the proving pose when feasible, else upright on the target, the placed
    silhouette's overlap with ``obstacles`` when infeasible); the shapes are None when the mesh has
    nothing to draw (a defect, an empty silhouette; the verdict names it)."""
    import torch

    from learning.judge import judge_mesh
    from sim.feasibility import place

    with torch.no_grad():
        v = model.decode(z.to(next(model.parameters()).device))[0][0].cpu().numpy()
    verdict, poly = judge_mesh(task, v, model.faces.cpu().numpy(), model.decoder.template_vertices.cpu().numpy())
    if poly is None or poly.is_empty:
        return verdict, None, None
    placed = place(poly, verdict.pose if verdict.feasible else _fallback_pose(task, poly))
    hit = placed.intersection(obstacles) if obstacles is not None and not verdict.feasible else None
    return verdict, placed, hit


def polygons(shape) -> list:
    """The polygons of a shapely geometry (a polygon, a multi-polygon or a collection), none if empty."""
    if shape is None or shape.is_empty:
        return []
    return [p for p in getattr(shape, "geoms", [shape]) if p.geom_type == "Polygon" and not p.is_empty]


TOOL_COLOUR, INFEASIBLE_COLOUR = (1.0, 0.6, 0.0, 0.6), (0.5, 0.5, 0.5, 0.5)  # RGBA: a feasible tool, another


def _draw_tool(ax, model, task, z, obstacles) -> object:
    """``placed_tool`` drawn on ``ax``: a feasible tool orange, another grey with its overlap with
    the obstacles red, a mesh with nothing to draw named instead. Returns the verdict."""
    verdict, placed, hit = placed_tool(model, task, z, obstacles)
    if placed is None:  # nothing to draw: say why (a defective mesh, an empty silhouette)
        ax.text(0.5, 0.5, verdict.reason.split(" (")[0], transform=ax.transAxes, ha="center", va="center",
                fontsize=5, wrap=True, bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0})
        return verdict
    for p in polygons(placed):
        ax.fill(*p.exterior.xy, facecolor=TOOL_COLOUR if verdict.feasible else INFEASIBLE_COLOUR, edgecolor="k",
                linewidth=0.4)
    for p in polygons(hit):
        ax.fill(*p.exterior.xy, facecolor="red", edgecolor="none")
    return verdict


def draw_evolution(model, tasks: list, images: list, res, path: Path, n: int = 10, title: str = "",
                   names: list[str] | None = None) -> Path:
    """Rows: instances (spread over types); columns: decoded top-down silhouettes at recorded steps,
    over the task image, at the proving pose when feasible; overlap with obstacles in red.

    ``tasks``, ``images`` and ``names`` hold the TaskSpec, task image and row label of every
    instance of ``res``. The columns are the recorded steps of ``ImagineConfig.snapshots`` and the
    final one (a video records many more, ``toolsynth.evolution``)."""
    from learning.imagination import ImagineConfig
    from sim.dataset.sheet import show_task_image
    from sim.feasibility import obstacle_union

    plt = pyplot()
    by_type: dict[str, list[int]] = {}
    for k, t in enumerate(tasks):
        by_type.setdefault(t.scenario, []).append(k)
    picks: list[int] = []
    while len(picks) < min(n, len(tasks)):
        for t in sorted(by_type):
            if by_type[t] and len(picks) < n:
                picks.append(by_type[t].pop(0))
    last = max(res.snapshots)
    steps = sorted({s for s in ImagineConfig.snapshots if s in res.snapshots} | {last})
    if not picks:  # nothing to draw: no earlier run's strip left standing for this one
        Path(path).unlink(missing_ok=True)
        return Path(path)
    fig, axes = plt.subplots(len(picks), len(steps), figsize=(1.6 * len(steps), 1.7 * len(picks)), squeeze=False)
    for r, k in enumerate(picks):
        task, image, obstacles = tasks[k], images[k], obstacle_union(tasks[k])
        # the steps it took, then its final tool; after an early stop the row's last panels stay empty
        row = [s for s in steps if s < int(res.steps[k]) and s != last] + [last]  # its stop step: the final
        for ax in axes[r, len(row):]:
            ax.axis("off")
        for c, s in enumerate(row):
            ax = axes[r, c]
            show_task_image(ax, image)
            verdict = _draw_tool(ax, model, task, res.snapshots[s][k:k + 1], obstacles)
            p_s = float(res.trajectory[min(s, res.trajectory.shape[0] - 1), k])
            mark = "✓" if verdict.feasible else "✗"
            label = f"final (step {int(res.steps[k])})" if s == last else f"step {s}"
            ax.set_title(f"{label} σ={p_s:.3f} {mark}", fontsize=6)
        axes[r, 0].set_ylabel(names[k] if names else task.scenario, fontsize=7)
    fig.suptitle(f"tool evolution: {title}", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))  # room for the suptitle
    return save_figure(fig, path, dpi=100 if axes.size > 12 else 180)  # a few panels: drawn larger, readable


def video_steps(max_steps: int, n: int = 60) -> tuple[int, ...]:
    """The steps ``toolsynth imagine`` and the demo record: about ``n`` from 0 to ``max_steps``
    spaced evenly in log(step + 1), as imagination changes the tool most in its first steps, and
    the strip's (``ImagineConfig.snapshots``) up to ``max_steps``."""
    from learning.imagination import ImagineConfig

    spread = np.round(np.geomspace(1, max_steps + 1, n)) - 1
    return tuple(sorted({int(s) for s in spread} | {s for s in ImagineConfig.snapshots if s <= max_steps}))
