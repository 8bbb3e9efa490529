"""Silhouette -> polygon, and the 2D check judging silhouettes like exact polygons."""

import numpy as np
import pytest

from models.cameras import tool_topdown_camera
from models.tools import footprint, tool_mesh
from sim.errors import SpecError
from sim.feasibility import check
from sim.render import render_tool_views
from sim.scenarios import sample_task, sample_tool
from sim.silhouette import mask_to_polygon


def test_rectangle_mask_gives_its_metric_rectangle():
    mask = np.zeros((128, 128), bool)
    mask[10:30, 60:64] = True  # 20 rows x 4 columns
    poly = mask_to_polygon(mask)
    mpp = tool_topdown_camera().metres_per_pixel(128)
    assert poly.area == pytest.approx(80 * mpp**2, rel=1e-9)
    minx, miny, maxx, maxy = poly.bounds
    assert maxx - minx == pytest.approx(4 * mpp) and maxy - miny == pytest.approx(20 * mpp)
    assert minx == pytest.approx((60 - 64) * mpp)  # column 64 is x = 0
    assert maxy == pytest.approx((64 - 10) * mpp)  # row 0 is the top (+y)


def test_empty_and_bad_masks():
    assert mask_to_polygon(np.zeros((64, 64), bool)).is_empty
    with pytest.raises(SpecError, match="square"):
        mask_to_polygon(np.zeros((64, 32), bool))


def test_silhouette_polygon_matches_the_footprint():
    rng = np.random.default_rng(7)
    for _ in range(6):
        tool = sample_tool(rng)
        poly = mask_to_polygon(render_tool_views(tool_mesh(tool), 0, size=256)[1][12])
        exact = footprint(tool)
        iou = poly.intersection(exact).area / poly.union(exact).area
        assert iou > 0.85, (tool, iou)


def test_check_on_silhouettes_agrees_with_exact_polygons():
    rng = np.random.default_rng(11)
    tools = [sample_tool(rng) for _ in range(12)]
    sils = [mask_to_polygon(render_tool_views(tool_mesh(t), 0, size=256)[1][12]) for t in tools]
    agree = total = 0
    for s in "ABCDE":
        for _ in range(4):
            task = sample_task(s, rng)
            for t, sil in zip(tools, sils):
                agree += check(task, footprint(t)).feasible == check(task, sil).feasible
                total += 1
    assert agree / total >= 0.97, agree / total


def test_an_isolated_pixel_is_dropped_as_speckle():
    mask = np.zeros((128, 128), bool)
    mask[10:30, 60:64] = True  # 20 x 4 block
    mask[100, 20] = True  # one pixel, below the 2-pixel speckle limit
    poly = mask_to_polygon(mask)
    mpp = tool_topdown_camera().metres_per_pixel(128)
    assert poly.geom_type == "Polygon"
    assert poly.area == pytest.approx(80 * mpp**2, rel=1e-9)


def test_two_separate_blocks_give_a_multipolygon_of_both():
    mask = np.zeros((128, 128), bool)
    mask[10:30, 60:64] = True
    mask[80:100, 20:24] = True  # a second 20 x 4 block, apart from the first
    poly = mask_to_polygon(mask)
    mpp = tool_topdown_camera().metres_per_pixel(128)
    assert poly.geom_type == "MultiPolygon" and len(poly.geoms) == 2
    assert poly.area == pytest.approx(160 * mpp**2, rel=1e-9)
