"""The Kinova JACO arm and three-finger hand that ship with dm_control, mounted behind the boundary.

The hand's finger joints are removed and the fingers frozen part-closed around the grasp, and the
tool becomes a fixed child body of the hand (``validate.scene``): the simplest grasp that cannot
slip, so a failed rollout is about reach, collision or the button, never about grip force.
Gravity compensation is on for the arm's bodies, as in the JACO's own firmware, so its velocity
actuators track the plan without a steady sag.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from dm_control import mjcf

from validate.errors import ConfigError

#: MJCF prefix of the arm model once attached to the scene (``dm_control`` names ``model/``).
ARM_PREFIX = "jaco_arm/"
HAND_PREFIX = ARM_PREFIX + "jaco_hand/"
#: The six arm joints (dm_control ``kinova/jaco_arm.py``).
ARM_JOINTS: tuple[str, ...] = tuple(f"{ARM_PREFIX}joint_{i}" for i in range(1, 7))
#: Hand body (dm_control ``third_party/kinova/jaco_hand.xml``).
HAND_BODY = HAND_PREFIX + "hand"
#: Finger joint range [rad] (``jaco_hand.xml``: range="0.15 1.35").
FINGER_RANGE = (0.15, 1.35)
#: Peak joint speeds [rad/s] from Kinova's actuator datasheet, as in dm_control ``jaco_arm.py``:
#: 36 deg/s for the three large joints (KA-75+), 48 deg/s for the three small ones (KA-58).
MAX_JOINT_SPEED = np.deg2rad([36.0, 36.0, 36.0, 48.0, 48.0, 48.0])
#: A folded, hand-down posture inside the joint limits (joint_2 in [0.82, 5.46], joint_3 in
#: [0.33, 5.95] rad, ``jaco_arm.xml``); IK starts here. Chosen by hand: elbow up, hand above
#: the table in front of the base.
HOME_QPOS = (0.0, 3.6, 1.2, 0.0, 4.2, 0.0)


@dataclass(frozen=True)
class ArmConfig:
    """Where the arm stands and how its hand is closed.

    Attributes:
      base_xy: base position on the table [m] from the boundary's centre (0, y_b), so the arm
        stands behind the boundary of any task (y < 0). 0.45 m behind it
        the IK reached all of 110 random grasps 6.5-18 cm behind y_b across x in [-0.45, 0.45]
        (yaw within 57 deg); at 0.35 m the elbow had to cross y_b for a quarter of those in front
        of the base.
      base_yaw: rotation of the base about z [rad].
      finger_close: 0 (open) to 1 (closed) along ``FINGER_RANGE``; 0.5 leaves a 66 mm gap
        between the fingertips, wider than the widest generated handle (70 mm is the upper end,
        which the tips then slightly overlap: tool-finger contacts are excluded).
      gravity_compensation: compensate gravity on the arm, hand and tool bodies.
    """

    base_xy: tuple[float, float] = (0.0, -0.45)
    base_yaw: float = 0.0
    finger_close: float = 0.5
    gravity_compensation: bool = True

    def __post_init__(self) -> None:
        if len(self.base_xy) != 2 or not np.isfinite(self.base_xy).all():
            raise ConfigError(f"ArmConfig.base_xy must be a finite (x, y) [m], got {self.base_xy!r}")
        if not self.base_xy[1] < 0:
            raise ConfigError(f"ArmConfig.base_xy y must be negative, behind the boundary [m], got {self.base_xy[1]}")
        if not 0.0 <= self.finger_close <= 1.0:
            raise ConfigError(f"ArmConfig.finger_close must be in [0, 1], got {self.finger_close}")


def build_arm(cfg: ArmConfig) -> mjcf.RootElement:
    """The JACO arm with its hand attached at the wrist, fingers frozen; returns the arm's MJCF root.

    Attach it to a scene with ``scene.attach(root)`` (names then start with ``ARM_PREFIX``).
    """
    from dm_control.entities.manipulators.kinova import JacoArm

    arm = JacoArm()
    arm.attach(_frozen_hand(cfg.finger_close))
    if cfg.gravity_compensation:
        for body in arm.mjcf_model.find_all("body"):
            if type(body).__name__ != "_AttachmentFrame":  # the hand's mount frame takes no body attributes
                body.gravcomp = 1.0
    return arm.mjcf_model


def _frozen_hand(finger_close: float):
    """A ``JacoHand`` whose finger joints (and their actuators) are replaced by fixed angles."""
    from dm_control.entities.manipulators.kinova import JacoHand

    hand = JacoHand()
    angle = FINGER_RANGE[0] + finger_close * (FINGER_RANGE[1] - FINGER_RANGE[0])
    for actuator in hand.actuators:
        actuator.remove()
    for joint in list(hand.joints):
        body = joint.parent
        # A finger hinge turns about its body's z axis (the MJCF default hinge axis).
        body.quat = _quat_mul(np.asarray(body.quat, dtype=float), _axis_angle_quat((0.0, 0.0, 1.0), angle))
        joint.remove()
    return hand


@functools.lru_cache(maxsize=1)
def grip_site_in_hand() -> tuple[np.ndarray, np.ndarray]:
    """The grip site's position [m] and rotation matrix in the hand body's frame (``jaco_hand.xml``)."""
    import mujoco
    from dm_control.entities.manipulators.kinova import JacoHand

    site = JacoHand().grip_site
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(site.quat, dtype=float))
    return np.asarray(site.pos, dtype=float), rot.reshape(3, 3)


def fingertip_reach(finger_close: float) -> float:
    """How far [m] the fingers, frozen at ``finger_close``, reach beyond the grip site along its z axis."""
    import mujoco

    hand = _frozen_hand(finger_close)
    root = mjcf.RootElement()
    root.attach(hand.mjcf_model)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    site = model.site(hand.grip_site.full_identifier).id
    origin, rot = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
    reach = -np.inf
    for g in range(model.ngeom):
        mesh = model.geom_dataid[g]
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or mesh < 0:
            continue
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        verts = model.mesh_vert[start:start + count] @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        reach = max(reach, float(((verts - origin) @ rot)[:, 2].max()))
    return reach


def _axis_angle_quat(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * a])


def _quat_mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])
