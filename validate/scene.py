"""The validation scene: the task world of ``models.world`` with the sprung button, the JACO arm
mounted behind the boundary holding the tool (its CoACD hulls), a boundary guard and a video camera.

Collision bits (MuJoCo ``contype`` / ``conaffinity``): the world's geoms are 1/1 (MJCF default);
the JACO's are 3/2 (``jaco_arm.xml``), so the arm touches the world and itself. The tool's hulls
are 1/5: they touch the world, the arm and the button cap. The cap is 4/0 (``models.world``): it
touches only the tool, so it sinks into the table freely when pressed. Its slide joint's upper
stop is made hard (``BUTTON_STOP_SOLREF_STEPS``), so the preloaded spring holds the cap where the
plan expects it. The guard, a box filling the half-space y > y_b, is 2/0: it touches only geoms
whose conaffinity has bit 2, the arm's, so the tool may cross the boundary and the arm may not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from dm_control import mjcf

from models.world import task_model
from sim.specs import TaskSpec
from validate.arm import ARM_JOINTS, HAND_BODY, HAND_PREFIX, ArmConfig, build_arm
from validate.errors import ConfigError, SceneError
from validate.grasp import Grasp

TOOL_BODY = "tool"
TOOL_SITE = "tool_frame"
GUARD_GEOM = "boundary_guard"
VIDEO_CAMERA = "validate_view"
#: Guard extent [m]: from y_b to y_b + GUARD_DEPTH, |x| < GUARD_HALF_WIDTH, z up to GUARD_HEIGHT,
#: beyond anything the arm (0.9 m reach, Kinova datasheet) can touch from its base.
GUARD_DEPTH = 2.0
GUARD_HALF_WIDTH = 2.0
GUARD_HEIGHT = 2.0
#: Time constant of the button's joint limits, in timesteps. MuJoCo's default (0.02 s) is soft for
#: the 10 g cap: the 0.5 N net preload (``models.world``) held it 0.77 mm above its stop. Two
#: timesteps, the smallest MuJoCo recommends (docs, "Solver parameters"), leaves 0.09 mm.
BUTTON_STOP_SOLREF_STEPS = 2.0


@dataclass(frozen=True)
class SceneConfig:
    """The validation scene.

    Attributes:
      arm: arm placement and grasp.
      tool_density: tool density [kg/m^3]; 700 is wood (the tools are wood, metal or plastic
        looking; only the arm's tracking load depends on it).
      timestep: physics step [s]; 2 ms is MuJoCo's default and stable with the JACO's armature.
      video_size: width and height [px] of the video camera's images.
      camera_pos, camera_lookat: the video camera [m] (front right, above the workspace), from
        the boundary's centre (0, y_b, 0) as the arm's base is.
      camera_fovy: its vertical field of view [deg].
    """

    arm: ArmConfig = field(default_factory=ArmConfig)
    tool_density: float = 700.0
    timestep: float = 0.002
    video_size: int = 384
    camera_pos: tuple[float, float, float] = (1.25, 0.85, 1.1)
    camera_lookat: tuple[float, float, float] = (0.0, -0.12, 0.12)
    camera_fovy: float = 45.0

    def __post_init__(self) -> None:
        if not self.tool_density > 0:
            raise ConfigError(f"SceneConfig.tool_density must be positive [kg/m^3], got {self.tool_density}")
        if not 1e-4 <= self.timestep <= 0.01:
            raise ConfigError(f"SceneConfig.timestep must be in [1e-4, 0.01] s, got {self.timestep}")
        if not 64 <= self.video_size <= 2048:
            raise ConfigError(f"SceneConfig.video_size must be in [64, 2048] px, got {self.video_size}")


@dataclass
class Scene:
    """A compiled validation scene and the ids the planner and the rollout need.

    Attributes:
      model: the compiled MuJoCo model.
      arm_qpos, arm_dof: (6,) qpos / dof addresses of the arm joints.
      actuators: (6,) actuator ids of the arm's velocity actuators, in joint order.
      button_qpos: qpos address of the button's slide joint.
      tool_body: body id of the tool (a fixed child of the hand).
      tool_site: site id of the tool frame.
      geoms: geom id groups "arm" (the moving links, hand and fingers), "tool" (its hulls),
        "obstacles", "table", "guard", "button".
    """

    model: mujoco.MjModel
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    actuators: np.ndarray
    button_qpos: int
    tool_body: int
    tool_site: int
    geoms: dict[str, frozenset[int]]

    def set_grasp(self, grasp: Grasp) -> None:
        """Moves the tool in the hand to ``grasp`` (edits the compiled model's fixed body pose) and
        recomputes the constants MuJoCo derives from the bodies' placement at compile time (the
        inverse inertias that scale contact softness, ``mj_setConst``)."""
        self.model.body_pos[self.tool_body] = grasp.pos
        self.model.body_quat[self.tool_body] = grasp.quat
        mujoco.mj_setConst(self.model, mujoco.MjData(self.model))

    def group_of(self, geom: int) -> str:
        """The group name of a geom id ("other" when in none)."""
        for name, ids in self.geoms.items():
            if geom in ids:
                return name
        return "other"


def build_scene(task: TaskSpec, parts: tuple[np.ndarray, ...], visual: trimesh.Trimesh | None,
                cfg: SceneConfig = SceneConfig()) -> Scene:
    """Builds and compiles the scene for ``task`` with the tool (``parts``: convex hull vertices in the tool
    frame [m]; ``visual``: the full mesh, drawn but not colliding) in the hand; place it with ``set_grasp``."""
    root = task_model(task, size=cfg.video_size, sprung_button=True)
    root.option.timestep = cfg.timestep
    root.option.integrator = "implicitfast"
    root.compiler.angle = "radian"
    slide = root.find("joint", "button_slide")
    if slide is None:
        raise SceneError("models.world.task_model(sprung_button=True) made no joint 'button_slide'")
    slide.solreflimit = (BUTTON_STOP_SOLREF_STEPS * cfg.timestep, 1.0)
    _add_guard(root, task.boundary_y)
    _add_camera(root, cfg, task.boundary_y)

    arm_root = build_arm(cfg.arm)
    hand = arm_root.find("body", HAND_BODY[len("jaco_arm/"):])
    tool = hand.add("body", name=TOOL_BODY, gravcomp=1.0 if cfg.arm.gravity_compensation else 0.0)
    tool.add("site", name=TOOL_SITE, size=(0.005,), rgba=(1, 0, 1, 1), group=4)
    for i, verts in enumerate(parts):
        mesh = arm_root.asset.add("mesh", name=f"tool_hull{i}", vertex=np.asarray(verts).ravel().tolist())
        tool.add("geom", name=f"tool_hull{i}", type="mesh", mesh=mesh, contype=1, conaffinity=5,
                 density=cfg.tool_density, rgba=(0.8, 0.5, 0.2, 0.35), group=3, condim=3)
    if visual is not None:
        mesh = arm_root.asset.add("mesh", name="tool_visual", vertex=np.asarray(visual.vertices).ravel().tolist(),
                                  face=np.asarray(visual.faces).ravel().tolist())
        tool.add("geom", name="tool_visual", type="mesh", mesh=mesh, contype=0, conaffinity=0, mass=0,
                 rgba=(0.72, 0.45, 0.2, 1.0), group=1)
    frame = root.attach(arm_root)
    for body in arm_root.find_all("body"):
        if getattr(body, "name", None) and body.name.startswith("b_finger"):
            root.contact.add("exclude", body1=tool, body2=body)
    frame.pos = (cfg.arm.base_xy[0], task.boundary_y + cfg.arm.base_xy[1], 0.0)
    frame.euler = (0.0, 0.0, cfg.arm.base_yaw)
    try:
        model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    except ValueError as exc:
        raise SceneError(f"the validation scene did not compile: {exc}") from exc
    return _index(model, len(task.obstacles), HAND_PREFIX + TOOL_BODY, HAND_PREFIX + TOOL_SITE)


def _add_guard(root: mjcf.RootElement, boundary_y: float) -> None:
    root.worldbody.add("geom", name=GUARD_GEOM, type="box", contype=2, conaffinity=0, group=3,
                       size=(GUARD_HALF_WIDTH, GUARD_DEPTH / 2, GUARD_HEIGHT / 2),
                       pos=(0.0, boundary_y + GUARD_DEPTH / 2, GUARD_HEIGHT / 2), rgba=(1, 0, 0, 0.1))


def _add_camera(root: mjcf.RootElement, cfg: SceneConfig, boundary_y: float) -> None:
    pos = np.asarray(cfg.camera_pos, dtype=float) + (0.0, boundary_y, 0.0)
    forward = np.asarray(cfg.camera_lookat, dtype=float) + (0.0, boundary_y, 0.0) - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    root.worldbody.add("camera", name=VIDEO_CAMERA, pos=pos.tolist(), xyaxes=[*right, *up], fovy=cfg.camera_fovy)


def _index(model: mujoco.MjModel, n_obstacles: int, tool_name: str, site_name: str) -> Scene:
    def gid(name: str) -> int:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if i < 0:
            raise SceneError(f"the scene has no geom {name!r}")
        return i

    joints = [model.joint(name) for name in ARM_JOINTS]
    arm_qpos = np.array([j.qposadr[0] for j in joints])
    arm_dof = np.array([j.dofadr[0] for j in joints])
    actuators = np.array([model.actuator(name).id for name in ARM_JOINTS])
    tool_body = model.body(tool_name).id
    arm_root = model.body("jaco_arm/b_base").id
    arm_geoms, tool_geoms = set(), set()
    for g in range(model.ngeom):
        body = model.geom_bodyid[g]
        if body == tool_body:
            if model.geom_contype[g]:
                tool_geoms.add(g)
        elif _descends(model, body, arm_root) and model.body_weldid[body] != 0:
            arm_geoms.add(g)  # the base, welded to the world, never moves and rests on the table
    geoms = {
        "arm": frozenset(arm_geoms),
        "tool": frozenset(tool_geoms),
        "obstacles": frozenset(gid(f"obstacle{i}") for i in range(n_obstacles)),
        "table": frozenset({gid("table")}),
        "guard": frozenset({gid(GUARD_GEOM)}),
        "button": frozenset({gid("button_cap")}),
    }
    return Scene(model, arm_qpos, arm_dof, actuators, int(model.joint("button_slide").qposadr[0]),
                 tool_body, model.site(site_name).id, geoms)


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = model.body_parentid[body]
    return False

