"""The imagination video's frames: the world drawn where MuJoCo's task camera sees it."""

import numpy as np
import shapely

from sim.render import TaskRenderer
from sim.specs import Box, TaskSpec
from toolsynth.evolution import BANNER, SCALE, evolution_frame, world_to_pixels


def test_world_to_pixels_lands_on_what_the_task_camera_renders():
    task = TaskSpec("B", (0.17, 0.41), (Box.from_bounds(-0.45, 0.2, -0.05, 0.26, 0.12),))
    renderer = TaskRenderer()
    image = renderer.render(task)
    renderer.close()
    (c, r), = world_to_pixels(np.array([task.target]), image.shape[0])
    red, green, blue = image[int(r), int(c)].astype(int)
    assert green > red + 60 and green > blue + 60  # the green button
    (c, r), = world_to_pixels(np.array([[-0.25, 0.23]]), image.shape[0])
    red, green, blue = image[int(r), int(c)].astype(int)
    assert blue > red + 60 and blue > green + 30  # inside the blue obstacle
    (c, r), = world_to_pixels(np.array([[0.3, 0.1]]), image.shape[0])
    assert image[int(r), int(c)].min() > 200  # the empty table


def test_a_frame_draws_the_tool_where_it_lies_and_its_overlap_in_red():
    image = np.full((128, 128, 3), 255, dtype=np.uint8)
    tool = shapely.box(-0.1, 0.0, 0.1, 0.2)
    hit = shapely.box(0.0, 0.1, 0.1, 0.2)
    frame = evolution_frame(image, tool, hit, False, "a tool", (60, 60, 60))
    assert frame.shape == (BANNER + 128 * SCALE, 128 * SCALE, 3)
    size = 128 * SCALE
    ((c_in, r_in), (c_hit, r_hit), (c_out, r_out)) = world_to_pixels(
        np.array([[-0.05, 0.05], [0.05, 0.15], [0.3, 0.3]]), size)
    inside, overlap, outside = (frame[BANNER + int(r), int(c)].astype(int)
                                for c, r in ((c_in, r_in), (c_hit, r_hit), (c_out, r_out)))
    assert abs(inside[0] - inside[2]) < 10 and inside.max() < 230  # grey: an infeasible tool
    assert overlap[0] > 200 and overlap[1] < 60 and overlap[2] < 60  # red where it overlaps
    assert outside.min() == 255
    assert (frame[:BANNER] == (60, 60, 60)).all(axis=-1).mean() > 0.5  # the banner, mostly its colour
