"""MJCF builders for the task world (DESIGN §3): table, red boundary lines, green button, blue obstacles.

The world frame: x to the right, y away from the robot, z up, table top at z = 0. The front
boundary is the line y = ``TaskSpec.boundary_y``; two side lines run from it along +y. The
robot (``validate``) stands behind the front boundary (y < y_b).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from models.cameras import IMAGE_SIZE, task_camera
from sim.specs import WORKSPACE_DEPTH, WORKSPACE_HALF_WIDTH, TaskSpec  # the workspace's red lines [m]

if TYPE_CHECKING:  # dm_control is imported where a model is built: the constants below need none of it
    from dm_control import mjcf

#: Red line width [m] (drawn 2 px wide at the task camera's 7.8 mm per pixel).
LINE_WIDTH = 0.012
#: Table top half sizes [m]: covers the workspace and the robot's side of the boundary.
TABLE_HALF = (0.8, 0.8)
TABLE_CENTER = (0.0, 0.0)
#: Button geometry [m]: a green disc whose cap stands BUTTON_HEIGHT above the table.
BUTTON_HEIGHT = 0.012

RED = (0.85, 0.1, 0.1, 1.0)
GREEN = (0.1, 0.8, 0.15, 1.0)
BLUE = (0.1, 0.2, 0.9, 1.0)
TABLE_RGBA = (0.93, 0.93, 0.90, 1.0)


def new_model(name: str, size: int = IMAGE_SIZE) -> mjcf.RootElement:
    """An empty MJCF model with headless framebuffer of ``size`` and a shadowless top light."""
    from dm_control import mjcf

    root = mjcf.RootElement(model=name)
    root.visual.get_children("global").offwidth = size
    root.visual.get_children("global").offheight = size
    root.visual.get_children("quality").shadowsize = 0
    root.visual.headlight.ambient = (0.45, 0.45, 0.45)
    root.visual.headlight.diffuse = (0.5, 0.5, 0.5)
    root.worldbody.add("light", name="top_light", pos=(0, 0, 3), dir=(0, 0, -1), castshadow=False,
                       diffuse=(0.4, 0.4, 0.4))
    return root


def add_table(root: mjcf.RootElement) -> None:
    """The table top: a thin box whose upper face is z = 0."""
    root.worldbody.add("geom", name="table", type="box", size=(*TABLE_HALF, 0.02),
                       pos=(*TABLE_CENTER, -0.02), rgba=TABLE_RGBA, group=0)


def add_boundary(root: mjcf.RootElement, boundary_y: float) -> None:
    """The three red lines: front boundary y = y_b, side lines at x = +-WORKSPACE_HALF_WIDTH.

    They are drawn on the table and do not collide (contype = conaffinity = 0); the robot's
    boundary guard lives in ``validate``.
    """
    z = 0.0005
    half_w = WORKSPACE_HALF_WIDTH + LINE_WIDTH / 2
    root.worldbody.add("geom", name="boundary_front", type="box", size=(half_w, LINE_WIDTH / 2, z),
                       pos=(0.0, boundary_y, z), rgba=RED, contype=0, conaffinity=0)
    for side, x in (("left", -WORKSPACE_HALF_WIDTH), ("right", WORKSPACE_HALF_WIDTH)):
        root.worldbody.add("geom", name=f"boundary_{side}", type="box",
                           size=(LINE_WIDTH / 2, WORKSPACE_DEPTH / 2, z),
                           pos=(x, boundary_y + WORKSPACE_DEPTH / 2, z), rgba=RED, contype=0, conaffinity=0)


#: Collision bit of the button cap: it collides only with geoms whose conaffinity has this bit
#: (the tool's hulls in ``validate``), never with the table it stands in.
BUTTON_CONTYPE = 4
#: Sprung button [N/m, m]: preloaded against its upper stop (springref above it), so its own
#: 10 g never sags it and a press of 4 mm takes 200 * (0.003 + 0.004) = 1.4 N.
BUTTON_STIFFNESS = 200.0
BUTTON_PRELOAD = 0.003
#: Damping of the button's slide [N s/m]: 0.71 of critical, 2 sqrt(200 N/m x 0.01 kg) = 2.83, so
#: the cap follows a press without ringing.
BUTTON_DAMPING = 2.0
BUTTON_TRAVEL = 0.8 * BUTTON_HEIGHT


def add_button(root: mjcf.RootElement, task: TaskSpec, sprung: bool = False) -> mjcf.Element:
    """The green target button at ``task.target``.

    With ``sprung`` the cap sits on a vertical slide joint with a preloaded spring
    (``validate`` presses it); otherwise it is a fixed disc (dataset renders).
    """
    x, y = task.target
    body = root.worldbody.add("body", name="button", pos=(x, y, 0.0))
    if sprung:
        body.add("joint", name="button_slide", type="slide", axis=(0, 0, 1), range=(-BUTTON_TRAVEL, 0),
                 limited=True, stiffness=BUTTON_STIFFNESS, damping=BUTTON_DAMPING, springref=BUTTON_PRELOAD)
    body.add("geom", name="button_cap", type="cylinder", size=(task.target_radius, BUTTON_HEIGHT / 2),
             pos=(0, 0, BUTTON_HEIGHT / 2), rgba=GREEN, mass=0.01, contype=BUTTON_CONTYPE, conaffinity=0)
    return body


def add_obstacles(root: mjcf.RootElement, task: TaskSpec) -> None:
    """Blue obstacle boxes standing on the table (tall enough that a tool cannot pass over)."""
    for i, box in enumerate(task.obstacles):
        root.worldbody.add("geom", name=f"obstacle{i}", type="box", size=(box.hx, box.hy, box.height / 2),
                           pos=(box.cx, box.cy, box.height / 2), rgba=BLUE)


def task_model(task: TaskSpec, size: int = IMAGE_SIZE, sprung_button: bool = False) -> mjcf.RootElement:
    """The full task scene with its top-down task camera ``task_top``."""
    root = new_model(f"task_{task.scenario}", size)
    add_table(root)
    add_boundary(root, task.boundary_y)
    add_button(root, task, sprung=sprung_button)
    add_obstacles(root, task)
    root.worldbody.add("camera", **task_camera().mjcf_attributes())
    return root
