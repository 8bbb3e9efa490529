"""A task read back from its own MuJoCo render: geometry within a pixel, type, and the 2D check's verdict."""

import dataclasses

import numpy as np
import pytest

from models.tools import footprint
from sim.errors import SpecError
from sim.feasibility import check
from sim.render import TaskRenderer
from sim.scenarios import sample_task, sample_tool
from sim.specs import SCENARIO_TYPES, Box
from sim.task_image import geometry_error, layout_type, task_from_image


@pytest.mark.parametrize("size", [128, 512])
def test_every_type_reads_back_within_a_pixel(size):
    """Each edge within three quarters of a pixel: a pixel counts once it is about half covered."""
    rng = np.random.default_rng(7)
    renderer = TaskRenderer(size)
    pixel = 1.0 / size  # the task camera covers 1.0 m
    try:
        for scenario in SCENARIO_TYPES:
            for _ in range(12):
                task = sample_task(scenario, rng)
                parsed = task_from_image(renderer.render(task))
                assert parsed.scenario == scenario
                assert geometry_error(task, parsed) <= 0.75 * pixel
                assert abs(parsed.target_radius - task.target_radius) <= pixel / 2
    finally:
        renderer.close()


def test_the_2d_check_on_the_read_back_task_mostly_agrees():
    """Only tools within about a pixel of the task's margins can be judged otherwise."""
    rng = np.random.default_rng(3)
    renderer = TaskRenderer()
    agree = n = 0
    try:
        for scenario in SCENARIO_TYPES:
            for _ in range(20):
                task, tool = sample_task(scenario, rng), sample_tool(rng)
                parsed = task_from_image(renderer.render(task))
                agree += check(task, footprint(tool)).feasible == check(parsed, footprint(tool)).feasible
                n += 1
    finally:
        renderer.close()
    assert agree / n >= 0.95


def test_layout_types_follow_the_samplers_rules():
    wall = Box.from_bounds(-0.2, 0.30, 0.2, 0.33)
    assert layout_type((0.0, 0.35), ()) == "A"
    assert layout_type((0.0, 0.35), (wall,)) == "C"
    assert layout_type((0.0, 0.35), (Box.from_bounds(-0.45, 0.30, 0.2, 0.33),)) == "D"
    band = (Box.from_bounds(-0.45, 0.2, -0.02, 0.25), Box.from_bounds(0.03, 0.2, 0.45, 0.25))
    assert layout_type((0.05, 0.32), band) == "B"  # within reach of the gap at x = 0.005
    assert layout_type((-0.25, 0.32), band) == "E"  # a passage 0.25 m to the side: E's layout
    assert layout_type((0.0, 0.35), (wall, band[0], band[1])) == "E"


def test_images_that_are_not_task_images_are_refused():
    with pytest.raises(SpecError, match="square"):
        task_from_image(np.full((128, 64, 3), 255, np.uint8))
    with pytest.raises(SpecError, match="multiple of 128"):
        task_from_image(np.full((100, 100, 3), 255, np.uint8))
    with pytest.raises(SpecError, match="green button"):
        task_from_image(np.full((128, 128, 3), 255, np.uint8))
    noise = np.random.default_rng(0).integers(0, 256, (128, 128, 3), dtype=np.uint8)  # some of every colour
    with pytest.raises(SpecError, match=r"the geometry read off the image is no task \(TaskSpec\..*dataset's camera"):
        task_from_image(noise)


def _drawn(size: int = 128) -> tuple[np.ndarray, dict]:
    """A task image painted pixel by pixel on a light table, and the pixel rectangles painted:
    a 6 x 6 green button, a red front line and a blue box whose left column is purple (where an
    obstacle covers a red side line it is red and blue at once)."""
    image = np.full((size, size, 3), 200, np.uint8)
    parts = {"button": (61, 37, 67, 43), "line": (40, 100, 88, 101), "box": (10, 50, 20, 60)}  # (u0, v0, u1, v1)

    def paint(rect, rgb):
        u0, v0, u1, v1 = rect
        image[v0:v1, u0:u1] = rgb

    paint(parts["button"], (20, 220, 20))
    paint(parts["line"], (230, 20, 20))
    paint(parts["box"], (20, 20, 220))
    paint((10, 50, 11, 60), (220, 20, 220))  # purple
    return image, parts


def test_a_drawn_task_reads_back_at_its_pixel_edges_and_centres():
    from models.cameras import task_camera

    cam = task_camera()
    image, parts = _drawn()
    parsed = task_from_image(image)
    u0, v0, u1, v1 = parts["button"]
    # the button's pixels centre on the corner shared by its middle four pixels
    assert parsed.target == pytest.approx(tuple(cam.unproject_plane((u0 + u1) / 2, (v0 + v1) / 2, 128)), abs=1e-4)
    assert parsed.target_radius == pytest.approx(np.sqrt(36 / np.pi) * cam.metres_per_pixel(128), abs=1e-4)
    assert parsed.boundary_y == pytest.approx(float(cam.unproject_plane(64, parts["line"][1] + 0.5, 128)[1]), abs=1e-4)
    (box,) = parsed.obstacles  # the purple column belongs to the box
    u0, v0, u1, v1 = parts["box"]
    (x0, y1), (x1, y0) = cam.unproject_plane(np.array([u0, u1]), np.array([v0, v1]), 128)
    assert box.bounds == pytest.approx((x0, y0, x1, y1), abs=1e-4)


def test_geometry_error_is_the_worst_edge_and_infinite_for_other_boxes():
    wall = Box.from_bounds(-0.2, 0.30, 0.2, 0.33)
    task = sample_task("A", np.random.default_rng(0))
    task_c = dataclasses.replace(task, scenario="C", obstacles=(wall,))
    moved = dataclasses.replace(task_c, obstacles=(Box.from_bounds(-0.2, 0.30, 0.203, 0.33),))  # one edge 3 mm out
    assert geometry_error(task_c, task_c) == 0.0
    assert geometry_error(task_c, moved) == pytest.approx(0.003)
    extra = dataclasses.replace(task_c, obstacles=(wall, Box.from_bounds(0.3, 0.1, 0.4, 0.15)))
    assert geometry_error(task_c, extra) == float("inf")  # a box too many, though the wall is matched exactly
