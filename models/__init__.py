"""MuJoCo models of the world (DESIGN §2-3): cameras, parametric tools and MJCF builders.

``models.cameras`` and ``models.tools`` need no MuJoCo; the MJCF builders (``models.world``,
``models.tool_scene``) import dm_control and are imported on use.
"""

from models.cameras import OrthoCamera, task_camera, tool_cameras, tool_topdown_camera
from models.tools import TEXTURES, footprint, tool_mesh

__all__ = ["TEXTURES", "OrthoCamera", "footprint", "task_camera", "tool_cameras", "tool_mesh", "tool_topdown_camera"]
