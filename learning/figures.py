"""Figures of the imagination experiment: σ trajectories and tool-evolution strips over the task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

TYPE_COLOURS = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red", "E": "tab:purple"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_trajectories(res, types: list[str], path: Path, title: str = "") -> Path:
    """σ's success probability against the step, one line per instance, coloured by type."""
    plt = _plt()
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
    ax.axhline(0.997, color="k", linestyle=":", linewidth=0.8, label="γ = 0.997")
    ax.set_xscale("log")
    ax.set_xlabel("step + 1")
    ax.set_ylabel("σ success probability")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _fallback_pose(task, poly):
    """Where to draw an infeasible tool: its top-most point on the target, upright."""
    from sim.specs import Pose

    coords = shapely.get_coordinates(poly)
    top = coords[np.argmax(coords[:, 1])]
    return Pose(task.target[0] - top[0], task.target[1] - top[1], 0.0, (float(top[0]), float(top[1])))


def draw_evolution(model, tasks: list, images: list, res, path: Path, n: int = 10, title: str = "",
                   names: list[str] | None = None) -> Path:
    """Rows: instances (spread over types); columns: decoded top-down silhouettes at recorded steps,
    over the task image, at the proving pose when feasible; overlap with obstacles in red.

    ``tasks``, ``images`` and ``names`` hold the TaskSpec, task image and row label of every
    instance of ``res``."""
    import torch

    from learning.judge import judge_mesh
    from sim.dataset.sheet import task_extent
    from sim.feasibility import place

    plt = _plt()
    by_type: dict[str, list[int]] = {}
    for k, t in enumerate(tasks):
        by_type.setdefault(t.scenario, []).append(k)
    picks: list[int] = []
    while len(picks) < min(n, len(tasks)):
        for t in sorted(by_type):
            if by_type[t] and len(picks) < n:
                picks.append(by_type[t].pop(0))
    steps = sorted(res.snapshots)
    if not picks:
        return Path(path)
    fig, axes = plt.subplots(len(picks), len(steps), figsize=(1.6 * len(steps), 1.7 * len(picks)), squeeze=False)
    faces = model.faces.cpu().numpy()
    template = model.decoder.template_vertices.cpu().numpy()
    for r, k in enumerate(picks):
        task, image = tasks[k], images[k]
        obstacles = shapely.union_all([shapely.box(*b.bounds) for b in task.obstacles]) if task.obstacles else None
        for c, s in enumerate(steps):
            ax = axes[r, c]
            ax.imshow(image, extent=task_extent(), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if s > int(res.steps[k]) and c > 0 and s != max(steps):
                ax.set_title(f"step {s}: stopped", fontsize=6)
                continue
            z = res.snapshots[s][k:k + 1].to(next(model.parameters()).device)
            with torch.no_grad():
                v = model.decode(z)[0][0].cpu().numpy()
            verdict, poly = judge_mesh(task, v, faces, template)
            if poly is not None and not poly.is_empty:
                pose = verdict.pose if verdict.feasible else _fallback_pose(task, poly)
                placed = place(poly, pose)
                colour = (1.0, 0.6, 0.0, 0.6) if verdict.feasible else (0.5, 0.5, 0.5, 0.5)
                for p in getattr(placed, "geoms", [placed]):
                    ax.fill(*p.exterior.xy, facecolor=colour, edgecolor="k", linewidth=0.4)
                if obstacles is not None and not verdict.feasible:
                    hit = placed.intersection(obstacles)
                    for p in getattr(hit, "geoms", [hit]):
                        if p.geom_type == "Polygon" and not p.is_empty:
                            ax.fill(*p.exterior.xy, facecolor="red", edgecolor="none")
            else:  # nothing to draw: say why (a defective mesh, an empty silhouette)
                ax.text(0.5, 0.5, verdict.reason.split(" (")[0], transform=ax.transAxes, ha="center", va="center",
                        fontsize=5, wrap=True, bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0})
            p_s = float(res.trajectory[min(s, res.trajectory.shape[0] - 1), k])
            mark = "✓" if verdict.feasible else "✗"
            label = f"final (step {int(res.steps[k])})" if s == max(steps) else f"step {s}"
            ax.set_title(f"{label} σ={p_s:.2f} {mark}", fontsize=6)
        axes[r, 0].set_ylabel(names[k] if names else task.scenario, fontsize=7)
    fig.suptitle(f"tool evolution: {title}", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))  # room for the suptitle
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
