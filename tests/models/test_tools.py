"""Tool footprints and meshes: the L outline's metric sizes and the mesh as the footprint extruded."""

import numpy as np
import pytest
from shapely.geometry import Point

from models.tools import footprint, tool_mesh
from sim.specs import ToolSpec

HOOK = ToolSpec("hook", 0.40, 0.03, 0.02, 0.12, "right")


def test_a_hook_bar_reaches_its_hook_length_past_the_handle_edge():
    poly = footprint(HOOK)
    # handle 0.03 wide + bar 0.12 past its edge = 0.15 m across, 0.40 m long, centred on the bounds
    assert poly.bounds == pytest.approx((-0.075, -0.20, 0.075, 0.20), abs=1e-12)
    # area: handle 0.40 x 0.03 plus the bar's 0.12 x 0.03 beyond the handle = 0.0120 + 0.0036
    assert poly.area == pytest.approx(0.0156, rel=1e-9)
    # the right hook's handle runs along x = -0.075 .. -0.045 and its bar along the far end y = 0.17 .. 0.20
    assert poly.contains(Point(-0.06, -0.19)) and poly.contains(Point(0.07, 0.185))
    assert not poly.contains(Point(0.07, 0.0)) and not poly.contains(Point(0.0, 0.15))


def test_a_tool_mesh_is_its_footprint_extruded_about_z_zero():
    for tool in (HOOK, ToolSpec("stick", 0.30, 0.04, 0.025)):
        mesh, poly = tool_mesh(tool), footprint(tool)
        assert mesh.is_watertight
        t = tool.thickness
        lo, hi = mesh.bounds
        assert lo == pytest.approx([*poly.bounds[:2], -t / 2], abs=1e-12)
        assert hi == pytest.approx([*poly.bounds[2:], t / 2], abs=1e-12)
        assert mesh.volume == pytest.approx(poly.area * t, rel=1e-9)  # a prism: area x thickness
        assert np.allclose(mesh.centroid[2], 0.0, atol=1e-12)
