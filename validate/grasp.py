"""The grasp: where on the tool the JACO hand holds it, and the tool's fixed transform in the hand.

The hand grasps from above (its approach axis straight down) at a point of the tool's footprint
behind the front boundary, its fingers closing across the tool's x axis (across a generated
tool's handle). The point is the one of the footprint, shrunk by ``inset`` (less on a thin
handle), that lies at least ``boundary_clearance`` behind y_b and is nearest to a comfortable spot
``preferred_setback`` behind y_b in front of the base; with no such point it is the footprint's rearmost point, and
the plan will report ``boundary`` if the hand cannot stay behind y_b.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from sim.specs import Pose
from validate.errors import ConfigError, MeshError

#: Gap [m] between the fingertips' lowest point and the tool's underside: the tips stay above
#: the table while the tool's underside is lowered onto the button cap (12 mm high, models.world).
FINGERTIP_CLEARANCE = 0.005
#: Half the widest gap [m] between two CoACD parts that still counts as one solid in the footprint.
#: The split between a hook's handle and its bar came out 0 to 0.1 mm apart; 1 mm is well below
#: the thinnest generated handle (15 mm, ``sim.scenarios.TOOL_RANGES``).
FOOTPRINT_MERGE = 0.001
#: Insets tried in turn, as fractions of ``GraspConfig.inset``: a handle narrower than twice the
#: inset (generated handles start at 15 mm, ``sim.scenarios.TOOL_RANGES``) vanishes under the full
#: inset, so it is halved until the shrunk outline keeps that part; 0 is the outline itself.
INSET_STEPS = (1.0, 0.5, 0.25, 0.0)


@dataclass(frozen=True)
class GraspConfig:
    """Where the grasp point is chosen [m].

    Attributes:
      boundary_clearance: how far behind y_b the grasp point must be. The hand is 51-55 mm in
        radius about its grip axis and the knuckles of half-closed fingers reach 58 mm
        (``jaco_hand.xml`` meshes), so 65 mm keeps the hand behind the boundary.
      preferred_setback: the preferred distance of the grasp behind y_b.
      inset: the grasp point is at least this far inside the footprint's outline.
    """

    boundary_clearance: float = 0.065
    preferred_setback: float = 0.12
    inset: float = 0.008

    def __post_init__(self) -> None:
        for name in ("boundary_clearance", "preferred_setback", "inset"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"GraspConfig.{name} must be a finite length >= 0 [m], got {value!r}")


@dataclass(frozen=True)
class Grasp:
    """A grasp point (tool frame xy) [m], and the tool's pose in the hand body's frame.

    Attributes:
      point: (x, y) in the tool frame [m].
      world_point: (x, y) in the world at the planned pose [m].
      setback: y_b minus the world point's y [m] (positive: behind the boundary).
      pos, quat: the tool frame in the hand body's frame (position [m], (w, x, y, z)).
    """

    point: tuple[float, float]
    world_point: tuple[float, float]
    setback: float
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


def footprint_of_hulls(parts: tuple[np.ndarray, ...]) -> Polygon:
    """Top-down footprint [m] of convex parts (tool frame): the union of their projected hulls.

    Parts closer than ``2 * FOOTPRINT_MERGE`` are joined (CoACD leaves hairline gaps between the
    parts of one solid); of still separate pieces the largest is kept.
    """
    polys = [shapely.convex_hull(shapely.MultiPoint(p[:, :2])) for p in parts]
    shape = shapely.union_all([p.buffer(FOOTPRINT_MERGE, join_style="mitre") for p in polys if p.area > 0])
    shape = shape.buffer(-FOOTPRINT_MERGE, join_style="mitre")
    if shape.is_empty:
        raise MeshError("the tool's convex parts have no top-down area")
    if shape.geom_type == "MultiPolygon":  # disconnected parts: keep the largest
        shape = max(shape.geoms, key=lambda g: g.area)
    return shape


def choose_grasp(footprint: Polygon, pose: Pose, boundary_y: float, z_min: float, base_xy: tuple[float, float],
                 finger_close: float, cfg: GraspConfig = GraspConfig()) -> Grasp:
    """Chooses the grasp point on ``footprint`` (tool frame) at ``pose`` and the tool-in-hand transform.

    ``z_min`` is the tool's lowest tool-frame z [m] (its underside).
    """
    world = shapely.affinity.affine_transform(
        footprint, [math.cos(pose.theta), -math.sin(pose.theta), math.sin(pose.theta), math.cos(pose.theta),
                    pose.x, pose.y])
    inners = [world.buffer(-cfg.inset * f) if f > 0 else world for f in INSET_STEPS]
    inners = [g for g in inners if not g.is_empty and g.area > 0] or [world]
    limit = shapely.box(-1e3, -1e3, 1e3, boundary_y - cfg.boundary_clearance)
    point = None
    for inner in inners:  # the largest inset whose outline still has a part behind the limit
        behind = inner.intersection(limit)
        if not behind.is_empty and behind.area > 0:
            y_pref = boundary_y - cfg.preferred_setback
            line = shapely.LineString([(-1e3, y_pref), (1e3, y_pref)])
            on_line = behind.intersection(line)
            if on_line.is_empty:  # the tool lies wholly in front of or behind the preferred line
                point = shapely.ops.nearest_points(behind, line)[0]
            else:  # on the preferred line, nearest to the base's x
                point = shapely.ops.nearest_points(on_line, Point(base_xy[0], y_pref))[0]
            break
    if point is None:  # nothing behind the limit: the rearmost point, from the largest inset that keeps it
        rears = [np.asarray(shapely.get_coordinates(g)) for g in inners]
        rears = [c[np.argmin(c[:, 1])] for c in rears]
        y_min = min(r[1] for r in rears)
        point = Point(next(r for r in rears if r[1] <= y_min + cfg.inset + 1e-9))
    wx, wy = float(point.x), float(point.y)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    gx, gy = c * (wx - pose.x) + s * (wy - pose.y), -s * (wx - pose.x) + c * (wy - pose.y)
    pos, quat = _tool_in_hand((gx, gy), z_min, fingertip_reach(finger_close) + FINGERTIP_CLEARANCE)
    return Grasp((gx, gy), (wx, wy), boundary_y - wy, pos, quat)


def _tool_in_hand(point: tuple[float, float], z_min: float, depth: float) -> tuple[tuple, tuple]:
    """The tool frame in the hand body frame: the grip site's z axis points down into the tool's top,
    its x axis along the tool's x, and the tool's underside below ``point`` sits ``depth`` along it."""
    from validate.arm import grip_site_in_hand

    hand_grip_pos, hand_grip_rot = grip_site_in_hand()
    # Grip frame from tool frame: rotation by pi about x (z flips down, y flips), then translation.
    rot = np.diag([1.0, -1.0, -1.0])
    trans = np.array([-point[0], point[1], depth + z_min])
    hand_rot = hand_grip_rot @ rot
    hand_pos = hand_grip_rot @ trans + hand_grip_pos
    return tuple(float(v) for v in hand_pos), tuple(float(v) for v in _mat_to_quat(hand_rot))


@functools.lru_cache(maxsize=8)
def fingertip_reach(finger_close: float) -> float:
    """How far [m] the frozen fingertips reach beyond the grip site along its approach (z) axis."""
    from validate.arm import fingertip_reach as measure

    return measure(finger_close)


def _mat_to_quat(m: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(m, dtype=float).ravel())
    return q
