"""MuJoCo models of the world (DESIGN §2-3): cameras, parametric tools and MJCF builders.

``models.cameras`` and ``models.tools`` need no MuJoCo; the MJCF builders (``models.world``,
``models.tool_scene``) import dm_control and are imported on use.

The names below are imported on first use, so that importing one light module of the package
(as the command line does for its flags) does not import the rest.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolsynth.lazy import lazy_exports

if TYPE_CHECKING:
    from models.cameras import OrthoCamera, task_camera, tool_cameras, tool_topdown_camera
    from models.tools import TEXTURES, footprint, tool_mesh

_MODULES = {  # module: the names it exports
    "models.cameras": ("OrthoCamera", "task_camera", "tool_cameras", "tool_topdown_camera"),
    "models.tools": ("TEXTURES", "footprint", "tool_mesh"),
}
__all__ = ["TEXTURES", "OrthoCamera", "footprint", "task_camera", "tool_cameras", "tool_mesh", "tool_topdown_camera"]
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
