"""Contact sheets: task images with the tool drawn at its proving pose, per type and label."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from models.cameras import task_camera
from sim.dataset.store import pyplot, save_figure
from sim.errors import DatasetError
from sim.specs import SCENARIO_TYPES, TaskSpec, ToolSpec, Verdict


def task_extent() -> list[float]:
    """[xmin, xmax, ymin, ymax] of the task camera image in world metres (for ``imshow``)."""
    cam = task_camera()
    cx, cy, _ = cam.lookat
    h = cam.extent / 2
    return [cx - h, cx + h, cy - h, cy + h]


def show_task_image(ax, image: np.ndarray) -> None:
    """The task image in world coordinates, the axes held to its frame: a tool drawn past the image
    (its handle far behind the front boundary) is cut at the frame, so panels keep one scale."""
    extent = task_extent()
    ax.imshow(image, extent=extent, interpolation="nearest")
    ax.set_xlim(extent[:2])
    ax.set_ylim(extent[2:])
    ax.set_autoscale_on(False)
    ax.set_xticks([])
    ax.set_yticks([])


def draw_task(ax, image: np.ndarray, task: TaskSpec, tool: ToolSpec | None, verdict: Verdict | None,
              title: str = "", polygon=None) -> None:
    """Draws a task image in world coordinates and, if feasible, the tool at its proving pose."""
    from models.tools import footprint
    from sim.feasibility import place

    show_task_image(ax, image)
    if verdict is not None and verdict.pose is not None and (tool is not None or polygon is not None):
        placed = place(polygon if polygon is not None else footprint(tool), verdict.pose)
        for p in getattr(placed, "geoms", [placed]):
            xs, ys = p.exterior.xy
            ax.fill(xs, ys, facecolor=(1.0, 0.6, 0.0, 0.55), edgecolor=(0.4, 0.2, 0.0), linewidth=0.8)
        ax.plot(*task.target, marker="+", color="k", markersize=6)
    if title:
        ax.set_title(title, fontsize=7)


def sheet_examples(reader, per_cell: int) -> dict[str, dict[int, list[int]]]:
    """The items a contact sheet shows: for every type the split holds, {1: feasible, 0: infeasible}
    items, the first ``per_cell`` of each in split order (fewer where the split has fewer)."""
    labels = reader.labels[:, 0]  # the task's first tool, the one a sheet draws
    out: dict[str, dict[int, list[int]]] = {}
    for t in SCENARIO_TYPES:
        of_type = reader.scenario == SCENARIO_TYPES.index(t)
        if of_type.any():
            out[t] = {lab: [int(i) for i in np.nonzero(of_type & (labels == lab))[0][:per_cell]] for lab in (1, 0)}
    return out


def contact_sheet(reader, out: Path, per_cell: int = 2, dpi: int = 110) -> Path:
    """For each type: ``per_cell`` feasible and infeasible examples (task + pose, and the tool's top view)."""
    if per_cell < 1:
        raise DatasetError(f"--per-cell must be >= 1, got {per_cell}")
    from matplotlib.backend_bases import FigureCanvasBase

    plt = pyplot()
    formats = FigureCanvasBase.get_supported_filetypes()
    if Path(out).suffix.lstrip(".").lower() not in formats:
        raise DatasetError(f"--out {out}: unsupported image format {Path(out).suffix!r}; use one of "
                           f"{sorted('.' + k for k in formats)}")

    examples = sheet_examples(reader, per_cell)
    per_cell = max([1, *(len(items) for by_label in examples.values() for items in by_label.values())])  # no empty columns
    shown = [lab for lab in (1, 0) if any(by_label[lab] for by_label in examples.values())] or [1, 0]
    cols = 2 * len(shown) * per_cell
    fig, axes = plt.subplots(len(examples), cols, figsize=(cols * 1.35, len(examples) * 1.7), squeeze=False)
    for r, (t, by_label) in enumerate(examples.items()):
        for lab_col, lab in enumerate(shown):
            idx = by_label[lab]
            for k in range(per_cell):
                ax_task = axes[r, lab_col * 2 * per_cell + 2 * k]
                ax_tool = axes[r, lab_col * 2 * per_cell + 2 * k + 1]
                ax_task.axis("off")
                ax_tool.axis("off")
                if k >= len(idx):
                    continue
                i = idx[k]
                j = int(reader.tool_ids[i][0])
                tool = reader.tool_spec(j)
                v = reader.verdicts(i)[0]
                ax_task.axis("on")
                draw_task(ax_task, reader.task_image(i), reader.task(i), tool, v,
                          f"{t} {'feasible' if lab else 'infeasible'}")
                rgb, _ = reader.tool_views(j, [12])
                ax_tool.imshow(rgb[0])
                ax_tool.set_title(f"{tool.kind} {tool.handle_length * 100:.0f}x{tool.handle_width * 100:.1f} cm"
                                  + (f", hook {tool.hook_length * 100:.0f} {tool.hook_side[0].upper()}"
                                     if tool.kind == "hook" else ""), fontsize=5.5)
                ax_tool.axis("off")
                if not lab:
                    ax_task.set_xlabel(textwrap.fill(v.reason, 34, max_lines=3, placeholder=" ..."), fontsize=5)
    title = {(1, 0): "feasible (left, tool at its proving pose) and infeasible (right)",
             (0,): "infeasible pairs only (the split has no feasible ones)",
             (1,): "feasible pairs only (tool at its proving pose; the split has no infeasible ones)"}[tuple(shown)]
    fig.suptitle(f"{reader.split}: {title}", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, out, dpi)
