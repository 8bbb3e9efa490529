"""Renders from the real MuJoCo renderer: colours where the world puts them, metric scale."""

import numpy as np
import pytest
import trimesh

from learning.template import TemplateConfig, make_template
from models.cameras import task_camera, tool_topdown_camera
from models.tools import footprint, tool_mesh
from sim.errors import RenderError
from sim.render import MeshViews, TaskRenderer, render_tool_views, render_topdown_silhouette
from sim.specs import Box, TaskSpec, ToolSpec


def _pixel(cam, x, y):
    u, v, _ = cam.project(np.array([x, y, 0.0]))
    return int(v), int(u)


def dominant(rgb, channel, margin=60):
    others = [c for c in range(3) if c != channel]
    return all(rgb[channel] > rgb[c] + margin for c in others)


def test_task_image_shows_button_boundary_and_obstacles():
    task = TaskSpec("B", (0.1, 0.4), (Box.from_bounds(-0.3, 0.2, 0.0, 0.3),))
    r = TaskRenderer()
    img = r.render(task).astype(int)
    cam = task_camera()
    assert dominant(img[_pixel(cam, 0.1, 0.4)], 1)  # green button
    assert dominant(img[_pixel(cam, 0.2, 0.0)], 0)  # red front boundary line at y = 0
    assert dominant(img[_pixel(cam, -0.15, 0.25)], 2)  # blue obstacle
    assert (img[_pixel(cam, 0.3, 0.5)] > 180).all()  # bright table
    # A second task re-uses the pooled model: the button and the obstacle really move.
    img2 = r.render(TaskSpec("A", (-0.2, 0.3))).astype(int)
    assert dominant(img2[_pixel(cam, -0.2, 0.3)], 1)
    assert not dominant(img2[_pixel(cam, 0.1, 0.4)], 1)
    assert not dominant(img2[_pixel(cam, -0.15, 0.25)], 2)
    shifted = r.render(TaskSpec("A", (-0.2, 0.2), boundary_y=-0.1)).astype(int)  # the lines move with y_b
    assert dominant(shifted[_pixel(cam, 0.2, -0.1)], 0) and not dominant(shifted[_pixel(cam, 0.2, 0.0)], 0)
    for unseen in (TaskSpec("A", (0.0, 0.7), boundary_y=0.2), TaskSpec("A", (0.0, 0.1), boundary_y=-0.4)):
        with pytest.raises(RenderError, match=r"the task camera sees y in \(-0.35, 0.65\) m"):
            r.render(unseen)  # a button or front line off the image: refused, not drawn without it
    r.close()


def test_tool_silhouette_has_metric_scale():
    tool = ToolSpec("stick", 0.5, 0.05, 0.02)
    rgb, sil = render_tool_views(tool_mesh(tool), 0)
    assert rgb.shape == (13, 128, 128, 3) and sil.shape == (13, 128, 128)
    top = sil[12]
    mpp = tool_topdown_camera().metres_per_pixel()
    rows, cols = np.nonzero(top)
    assert abs((rows.max() - rows.min() + 1) * mpp - 0.5) <= 1.5 * mpp
    assert abs((cols.max() - cols.min() + 1) * mpp - 0.05) <= 1.5 * mpp
    assert abs(top.sum() * mpp**2 - footprint(tool).area) / footprint(tool).area < 0.15
    for k in range(12):
        assert sil[k].any() and not sil[k][0].any()  # in frame, not touching the border


def test_hook_side_is_visible_from_above():
    left = render_tool_views(tool_mesh(ToolSpec("hook", 0.4, 0.03, 0.02, 0.2, "left")), 0)[1][12]
    right = render_tool_views(tool_mesh(ToolSpec("hook", 0.4, 0.03, 0.02, 0.2, "right")), 0)[1][12]
    mirrored = right[:, ::-1]  # mirror images about the image's vertical axis, to a pixel's rounding
    assert left.sum() > 0.02 * left.size and (left & mirrored).sum() / (left | mirrored).sum() > 0.99
    top_rows = slice(0, 64)
    cols = np.nonzero(left[top_rows].any(axis=0))[0]
    assert cols.mean() < 64  # the left hook's bar reaches to -x (image left) at the far (+y, top) end


def test_renderers_in_one_process_do_not_share_framebuffers():
    # A task renderer used after a tool renderer was created and freed must still draw its own frame.
    r = TaskRenderer()
    plain = TaskSpec("A", (0.0, 0.3))
    first = r.render(plain)
    r.render(TaskSpec("B", (0.1, 0.4), (Box.from_bounds(-0.3, 0.2, 0.0, 0.3),)))
    render_tool_views(tool_mesh(ToolSpec("stick", 0.3, 0.02, 0.02)), 0)
    assert (r.render(plain) == first).all()
    # an image larger than the GL context's own surface: drawn at full size, the live renderer unharmed
    hook = tool_mesh(ToolSpec("hook", 0.4, 0.03, 0.02, 0.12, "left"))
    big = render_topdown_silhouette(hook, 1024)
    small = render_topdown_silhouette(hook, 256)
    assert big.shape == (1024, 1024) and abs(big.sum() / 16 - small.sum()) < 0.1 * small.sum()  # edge pixels
    assert (r.render(plain) == first).all()
    r.close()


def test_reused_topdown_model_draws_each_mesh_as_a_fresh_compile_does():
    v0, f = make_template(TemplateConfig())
    v0, f = np.asarray(v0, dtype=float), np.asarray(f)
    rng = np.random.default_rng(0)
    fast = MeshViews(trimesh.Trimesh(v0, f, process=False), 256)
    masks = []
    for k in range(4):  # bent, shifted and scaled copies: the compiler would recentre each differently
        v = v0 * rng.uniform(0.5, 2.0, 3) + rng.normal(0, 0.02, 3)
        v[:, 0] += 0.3 * v[:, 1] ** 2 * (k - 1.5)
        want = render_topdown_silhouette(trimesh.Trimesh(v, f, process=False), 256)
        got = fast(v)
        assert want.any() and (got == want).all()
        masks.append(got)
    assert not (masks[0] == masks[1]).all()
    with pytest.raises(RenderError, match="finite vertices"):
        fast(v0[:-1])
    fast.close()


def test_task_obstacle_keeps_its_length_along_x_and_its_width_along_y():
    # a 0.6 m x 0.04 m bar along x, centred at (0, 0.22): pooled geoms are resized, not only moved
    task = TaskSpec("B", (0.2, 0.45), (Box.from_bounds(-0.3, 0.2, 0.3, 0.24),))
    r = TaskRenderer()
    img = r.render(task).astype(int)
    r.close()
    cam = task_camera()
    assert dominant(img[_pixel(cam, -0.25, 0.22)], 2) and dominant(img[_pixel(cam, 0.25, 0.22)], 2)  # its ends
    assert not dominant(img[_pixel(cam, 0.0, 0.12)], 2)  # 0.1 m short of its near side (y = 0.2)
    assert not dominant(img[_pixel(cam, 0.0, 0.32)], 2)  # 0.08 m beyond its far side (y = 0.24)
