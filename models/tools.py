"""Parametric tools: the exact top-down footprint (shapely) and the mesh (trimesh) of a ToolSpec.

One source of truth: the mesh is the footprint extruded by the tool's thickness, so the 2D
check on the footprint and the rendered / simulated mesh describe the same solid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon

from models.errors import ModelError
from sim.specs import N_TEXTURES, ToolSpec


def footprint(tool: ToolSpec) -> Polygon:
    """Top-down polygon of the tool in the tool frame [m], centred on its bounding box."""
    w, length = tool.handle_width, tool.handle_length
    if tool.kind == "stick":
        poly = shapely.box(-w / 2, -length / 2, w / 2, length / 2)
        return shapely.normalize(poly)
    if tool.kind != "hook":  # a kind of sim.specs.TOOL_KINDS without its outline here
        raise ModelError(f"footprint: no outline for tool kind {tool.kind!r}; models.tools draws stick and hook")
    h = tool.hook_length
    s = 1.0 if tool.hook_side == "right" else -1.0
    # L outline: handle x in [-w/2, w/2], y in [0, L]; hook bar y in [L - w, L] reaching h past the edge.
    pts = np.array([
        (-w / 2, 0.0), (w / 2, 0.0), (w / 2, length - w), (w / 2 + h, length - w),
        (w / 2 + h, length), (-w / 2, length),
    ])
    pts[:, 0] *= s
    poly = Polygon(pts)
    minx, miny, maxx, maxy = poly.bounds
    poly = shapely.affinity.translate(poly, -(minx + maxx) / 2, -(miny + maxy) / 2)
    return shapely.normalize(shapely.make_valid(poly))


def tool_mesh(tool: ToolSpec) -> trimesh.Trimesh:
    """Watertight mesh of the tool: its footprint extruded to z in [-t/2, t/2] [m]."""
    mesh = trimesh.creation.extrude_polygon(footprint(tool), tool.thickness)
    mesh.apply_translation([0.0, 0.0, -tool.thickness / 2])
    return mesh


@dataclass(frozen=True)
class Texture:
    """A MuJoCo builtin texture preset for tools (``models.tool_scene``)."""

    builtin: str
    mark: str
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]


#: Eight presets: wood-, metal- and plastic-like colours with flat, checker and gradient patterns.
TEXTURES: tuple[Texture, ...] = (
    Texture("flat", "random", (0.55, 0.35, 0.18), (0.40, 0.24, 0.10)),
    Texture("checker", "none", (0.75, 0.60, 0.35), (0.60, 0.45, 0.25)),
    Texture("gradient", "none", (0.80, 0.80, 0.82), (0.45, 0.45, 0.50)),
    Texture("flat", "random", (0.30, 0.30, 0.32), (0.55, 0.55, 0.55)),
    Texture("checker", "none", (0.85, 0.55, 0.10), (0.25, 0.25, 0.25)),
    Texture("gradient", "none", (0.70, 0.20, 0.60), (0.35, 0.10, 0.30)),
    Texture("flat", "random", (0.95, 0.90, 0.70), (0.70, 0.65, 0.45)),
    Texture("checker", "none", (0.20, 0.55, 0.55), (0.10, 0.30, 0.30)),
)
assert len(TEXTURES) == N_TEXTURES
