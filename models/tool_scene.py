"""MJCF builders for tools: a tool mesh as a textured geom, and the tool-view scene.

The tool-view scene holds only the tool (centred at the origin, no table) with the 12 tool
cameras and the top-down tool camera of ``models.cameras``, so silhouettes are exact.
"""

from __future__ import annotations

import numpy as np
import trimesh
from dm_control import mjcf

from models.cameras import IMAGE_SIZE, tool_cameras, tool_topdown_camera
from models.errors import ModelError
from models.tools import TEXTURES
from models.world import new_model

TOOL_GEOM = "tool_geom"


def add_tool_assets(root: mjcf.RootElement, mesh: trimesh.Trimesh, texture: int, prefix: str = "tool") -> tuple:
    """Adds the mesh, texture and material assets; returns (mesh, material) elements."""
    if not 0 <= texture < len(TEXTURES):
        raise ModelError(f"texture must be in [0, {len(TEXTURES)}), got {texture}")
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=int)
    if len(v) < 4 or len(f) < 4 or not np.isfinite(v).all():
        raise ModelError(f"tool mesh must have >= 4 finite vertices and >= 4 faces, got {len(v)} and {len(f)}")
    tex = TEXTURES[texture]
    texture_el = root.asset.add("texture", name=f"{prefix}_tex", type="cube", builtin=tex.builtin,
                                mark=tex.mark, rgb1=tex.rgb1, rgb2=tex.rgb2, markrgb=tex.rgb2,
                                random=0.08, width=64, height=64)
    material = root.asset.add("material", name=f"{prefix}_mat", texture=texture_el, texuniform=True,
                              texrepeat=(8, 8), specular=0.2)
    # Shell inertia: decoded meshes need not be closed, and the tool-view scene never simulates them.
    mesh_el = root.asset.add("mesh", name=f"{prefix}_mesh", vertex=v.ravel().tolist(), face=f.ravel().tolist(),
                             inertia="shell")
    return mesh_el, material


def tool_view_model(mesh: trimesh.Trimesh, texture: int, size: int = IMAGE_SIZE) -> mjcf.RootElement:
    """A scene with only the tool at the origin and the 13 tool cameras."""
    root = new_model("tool_views", size)
    mesh_el, material = add_tool_assets(root, mesh, texture)
    root.worldbody.add("geom", name=TOOL_GEOM, type="mesh", mesh=mesh_el, material=material,
                       contype=0, conaffinity=0)
    for cam in (*tool_cameras(), tool_topdown_camera()):
        root.worldbody.add("camera", **cam.mjcf_attributes())
    return root
