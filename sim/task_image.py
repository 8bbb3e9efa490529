"""From a top-down task image back to its ``TaskSpec`` (``toolsynth imagine --task-image``).

The model reads only the image; the 2D check needs the geometry. A task image in the dataset's
convention (``models.cameras.task_camera``: orthographic, square, any multiple of 128 pixels)
shows the three colours of ``models.world``: blue obstacle boxes, the green button and the red
boundary lines on a light table. Each colour is told by how far its channel stands above the
others (``colour_masks``), so a pixel counts once it is at least about half covered. Every
connected blue region becomes the axis-aligned box of its pixels (the samplers' obstacles are
such boxes and never touch); the button is the centroid of the green pixels, with the radius of
a disc of their area; the front boundary is the median height of the red pixels between the
side lines. Each recovered edge lies within three quarters of a pixel of the true one (5.9 mm
at 128 px, ``tests/sim/test_task_image.py``).

The scenario type is read off the layout by the samplers' rules (``sim.scenarios``); it names
the figures and the verdict and plays no part in the check.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from models.cameras import IMAGE_SIZE, task_camera
from models.world import LINE_WIDTH
from sim.errors import SpecError
from sim.scenarios import B_TARGET_SPREAD, OBSTACLE_HEIGHT
from sim.specs import WORKSPACE_HALF_WIDTH as XW
from sim.specs import Box, TaskSpec

#: How far [0-255] a pixel's own channel must stand above the others to count as that colour:
#: about half of a fully covered pixel's lead (rendered, an obstacle's blue stands about 110
#: above its green, the button's green about 110 and the lines' red 190 above the rest, the
#: table's channels level).
COLOUR_MARGIN = 60
#: [m] Two boxes are B's band if the target lies within this distance of the gap's centre:
#: B's target is within ``B_TARGET_SPREAD`` of it, E's passage beside a wall at least 0.18 m
#: (half the narrowest wall, ``sim.scenarios``).
B_GAP_REACH = B_TARGET_SPREAD + 0.04


def colour_masks(image: np.ndarray) -> dict[str, np.ndarray]:
    """(H, W, 3) uint8 image -> {"red", "green", "blue"}: (H, W) bool masks.

    Blue is measured against green alone, so that a pixel an obstacle shares with a red side
    line (purple) stays blue: obstacles stand above the lines.
    """
    c = np.asarray(image).astype(np.int16)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    return {"red": r - np.maximum(g, b) >= COLOUR_MARGIN, "green": g - np.maximum(r, b) >= COLOUR_MARGIN,
            "blue": b - g >= COLOUR_MARGIN}


def layout_type(target: tuple[float, float], obstacles: tuple[Box, ...]) -> str:
    """The scenario type whose sampler makes this layout: A no obstacle; C / D one wall, D when it
    reaches a side line; B two boxes with the target near their gap; E otherwise."""
    if not obstacles:
        return "A"
    if len(obstacles) == 1:
        x0, _, x1, _ = obstacles[0].bounds
        return "D" if x0 <= -XW + LINE_WIDTH or x1 >= XW - LINE_WIDTH else "C"
    if len(obstacles) == 2:
        left, right = sorted(obstacles, key=lambda b: b.cx)
        gap_centre = (left.bounds[2] + right.bounds[0]) / 2
        return "B" if abs(target[0] - gap_centre) <= B_GAP_REACH else "E"
    return "E"


def task_from_image(image: np.ndarray) -> TaskSpec:
    """The ``TaskSpec`` drawn in a top-down task image (see the module docstring)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[-1] != 3 or image.shape[0] != image.shape[1] or image.dtype != np.uint8:
        raise SpecError(f"a task image must be square (H, H, 3) uint8 RGB, got shape {image.shape} {image.dtype}")
    size = image.shape[0]
    if size % IMAGE_SIZE:
        raise SpecError(f"a task image must be a multiple of {IMAGE_SIZE} pixels wide, got {size}")
    cam, masks = task_camera(), colour_masks(image)

    def world(u, v):
        return cam.unproject_plane(np.asarray(u, float), np.asarray(v, float), size)

    green = np.argwhere(masks["green"])
    if len(green) == 0:
        raise SpecError("no green button in the task image; is it a top-down task image of the dataset's camera?")
    target = world(green[:, 1].mean() + 0.5, green[:, 0].mean() + 0.5)
    radius = float(np.sqrt(len(green) / np.pi) * cam.metres_per_pixel(size))

    rows, cols = np.nonzero(masks["red"])
    xy = world(cols + 0.5, rows + 0.5)
    front = np.abs(xy[:, 0]) < XW - 2 * LINE_WIDTH
    if not front.any():
        raise SpecError("no red front boundary in the task image")
    boundary_y = float(np.median(xy[front, 1]))

    labels, _ = ndimage.label(masks["blue"])
    boxes = []
    for sl in ndimage.find_objects(labels):
        (x0, y1), (x1, y0) = world([sl[1].start, sl[1].stop], [sl[0].start, sl[0].stop])
        boxes.append(Box.from_bounds(round(float(x0), 4), round(float(y0), 4), round(float(x1), 4),
                                     round(float(y1), 4), OBSTACLE_HEIGHT))
    tx, ty = round(float(target[0]), 4), round(float(target[1]), 4)
    try:
        return TaskSpec(layout_type((tx, ty), tuple(boxes)), (tx, ty), tuple(boxes), round(boundary_y, 4),
                        round(radius, 4))
    except SpecError as exc:  # green, red and blue pixels, but not a task's
        raise SpecError(f"the geometry read off the image is no task ({exc}); is it a top-down task image of the "
                        f"dataset's camera?") from None


def geometry_error(task: TaskSpec, parsed: TaskSpec) -> float:
    """Largest distance [m] between the target, boundary and box edges of ``task`` and of
    ``parsed`` (each box matched with the nearest); infinite when the boxes differ in number."""
    if len(parsed.obstacles) != len(task.obstacles):
        return float("inf")
    edges = [min(np.abs(np.subtract(a.bounds, b.bounds)).max() for b in parsed.obstacles) for a in task.obstacles]
    target = np.abs(np.subtract(task.target, parsed.target))
    return float(max([*edges, *target, abs(task.boundary_y - parsed.boundary_y)]))
