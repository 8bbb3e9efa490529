"""Imagination as a video: the decoded tool at every recorded step, over its task image (MP4).

The frames are drawn as ``learning.figures.draw_evolution`` draws its panels (a feasible tool at
its proving pose in orange, another upright on the target in grey with its overlap with the
obstacles in red), straight into pixels with PIL, with the step, σ and the 2D verdict on a banner.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Banner colours (RGB): a tool the 2D check accepts, one it rejects, a rejected final tool.
_FEASIBLE, _INFEASIBLE, _FAILED = (20, 140, 40), (60, 60, 60), (180, 30, 30)
SCALE = 4  # the 128 px task image drawn at 512 px
BANNER = 96  # [px] above the image, for three lines of text; 512 + 96 is a multiple of the codec's 16 px blocks


def world_to_pixels(xy: np.ndarray, size: int) -> list[tuple[float, float]]:
    """Points (N, 2) [m] in the world as (column, row) pixels of a ``size`` px task image
    (``sim.dataset.sheet.task_extent``; row 0 at the far edge)."""
    from sim.dataset.sheet import task_extent

    xmin, xmax, ymin, ymax = task_extent()
    xy = np.asarray(xy, dtype=float)
    cols = (xy[:, 0] - xmin) / (xmax - xmin) * size
    rows = (ymax - xy[:, 1]) / (ymax - ymin) * size
    return list(zip(cols.tolist(), rows.tolist()))


def evolution_frame(image: np.ndarray, placed, hit, feasible: bool, text: str, colour: tuple[int, int, int]) -> np.ndarray:
    """(BANNER + 512, 512, 3) uint8: the task image (128 px) at 512 px with the placed tool and its
    overlap (shapely shapes or None, see ``learning.figures.placed_tool``), ``text`` on a banner."""
    from PIL import Image, ImageDraw

    from learning.figures import INFEASIBLE_COLOUR, TOOL_COLOUR, polygons
    from validate.video import overlay

    size = image.shape[0] * SCALE
    base = Image.fromarray(np.repeat(np.repeat(image, SCALE, 0), SCALE, 1)).convert("RGBA")
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    fill = tuple(round(255 * c) for c in (TOOL_COLOUR if feasible else INFEASIBLE_COLOUR))
    for p in polygons(placed):
        draw.polygon(world_to_pixels(p.exterior.coords, size), fill=fill, outline=(0, 0, 0, 255))
    for p in polygons(hit):
        draw.polygon(world_to_pixels(p.exterior.coords, size), fill=(255, 0, 0, 255))
    framed = np.empty((BANNER + size, size, 3), dtype=np.uint8)
    framed[:BANNER] = colour  # the banner's full height, whatever the number of lines on it
    framed[BANNER:] = np.asarray(Image.alpha_composite(base, layer).convert("RGB"))
    return overlay(framed, text, colour, max_lines=3)


def write_evolution_video(model, task, image: np.ndarray, res, path: Path, k: int = 0, fps: int = 10,
                          hold_seconds: float = 1.5) -> Path:
    """An MP4 of instance ``k`` of ``res`` (``learning.imagination.ImagineResult``) on ``task``: one
    frame per recorded step up to its stop (``res.snapshots``; ``learning.figures.video_steps``
    spreads them over the run), the last held for ``hold_seconds``."""
    import imageio.v2 as imageio

    from learning.figures import placed_tool
    from sim.dataset.store import atomic_path
    from sim.feasibility import obstacle_union

    obstacles = obstacle_union(task)
    stop, recorded = int(res.steps[k]), sorted(res.snapshots)
    # a stopped instance keeps its z, so the first record at or after its stop shows its final tool
    steps = [s for s in recorded if s < stop] + [next(s for s in recorded if s >= stop)]
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16)
        try:
            for i, s in enumerate(steps):
                verdict, placed, hit = placed_tool(model, task, res.snapshots[s][k:k + 1], obstacles)
                p = float(res.trajectory[min(s, res.trajectory.shape[0] - 1), k])
                last = i == len(steps) - 1
                said = "feasible" if verdict.feasible else verdict.reason.split(" (")[0]
                colour = _FEASIBLE if verdict.feasible else _FAILED if last else _INFEASIBLE
                frame = evolution_frame(image, placed, hit, verdict.feasible,
                                        f"{task.scenario}, step {min(s, stop)}: sigma {p:.3f}; 2D check: {said}",
                                        colour)
                for _ in range(1 + (round(hold_seconds * fps) if last else 0)):
                    writer.append_data(frame)
        finally:
            writer.close()
    return Path(path)
