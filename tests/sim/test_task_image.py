"""A task read back from its own MuJoCo render: geometry within a pixel, type, and the 2D check's verdict."""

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
