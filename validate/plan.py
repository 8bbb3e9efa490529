"""Planning with mink: joint waypoints that carry the tool above its planar pose and lower it onto the button.

Every waypoint is a full 6-D target for the tool frame (flat, yaw ``theta``, the contact point over
the target) solved by ``validate.ik`` (mink, with the arm's configuration limits and collision
avoidance against the table, the obstacles and the boundary guard), each warm-started from the
one before. Segment times follow the tool speed and the JACO's joint speed limits. The heights
are those of the tool's underside over the button cap (``underside_at``), which for a decoded
mesh can lie a few millimetres above its lowest point elsewhere. Where it lies so far above that
the tool, held flat, would meet the table before its underside over the cap reaches the press
height, the tool is tilted about a horizontal axis by the least angle that lifts every hull clear
of the table there (``press_tilt``), as a hand would tip a warped ruler onto a button.

A waypoint IK fails to converge for one of three reasons, found by relaxing the constraints in
turn from the last good configuration: reachable without the guard (``boundary``), reachable
without any collision avoidance (``collision``: the arm would hit the table or an obstacle), or
not reachable at all (``unreachable``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mink
import numpy as np

from models.world import BUTTON_HEIGHT, BUTTON_TRAVEL
from sim.specs import Pose, TaskSpec
from validate.arm import MAX_JOINT_SPEED
from validate.errors import ConfigError
from validate.ik import AVOID, IKConfig, ToolIK
from validate.scene import Scene
from validate.verdict import BOUNDARY, COLLISION, UNREACHABLE


@dataclass(frozen=True)
class PlanConfig:
    """Waypoints and speeds.

    The speeds and the settle time are set by hand, not taken from a datasheet. A speed halved or
    doubled, or the settle time 0 or doubled (``benchmarks/robot_constants_probe.py``,
    ``docs/benchmarks/robot_constants.json``), changes none of 100 val pairs' verdicts and at
    most 2 of 100 imagined tools' (tight fits on E that then touch an obstacle); holding every
    tool flat (``max_tilt`` 0) changes 4.

    Attributes:
      carry_clearance: tool underside above the tallest obstacle while carried [m].
      press_depth: how far below the cap's top the tool's underside is driven [m]; the cap
        travels 9.6 mm (``models.world``: 0.8 x BUTTON_HEIGHT).
      descent_step: spacing of the lowering waypoints [m].
      descent_speed, press_speed: tool speeds while lowering and pressing [m/s].
      speed_fraction: share of the JACO's peak joint speeds a segment may use.
      settle_time: pause before lowering [s].
      max_tilt: largest tilt [rad] of a tool whose underside over the cap lies above its lowest
        point elsewhere (``press_tilt``); 0 holds every tool flat.
      table_clearance: least height [m] of a tilted tool's hulls above the table at the press.
      ik: the IK's tolerances and margins.
    """

    carry_clearance: float = 0.05
    press_depth: float = 0.007
    descent_step: float = 0.03
    descent_speed: float = 0.12
    press_speed: float = 0.03
    speed_fraction: float = 0.8
    settle_time: float = 0.2
    max_tilt: float = math.radians(8.0)
    table_clearance: float = 0.001
    ik: IKConfig = field(default_factory=IKConfig)

    def __post_init__(self) -> None:
        if not 0 < self.press_depth < BUTTON_TRAVEL:
            raise ConfigError(f"PlanConfig.press_depth must be in (0, {BUTTON_TRAVEL:.4f}) m (the cap's "
                              f"travel), got {self.press_depth}")
        for name in ("carry_clearance", "descent_step", "descent_speed", "press_speed"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PlanConfig.{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.speed_fraction <= 1:
            raise ConfigError(f"PlanConfig.speed_fraction must be in (0, 1], got {self.speed_fraction}")
        if self.settle_time < 0:
            raise ConfigError(f"PlanConfig.settle_time must be >= 0 s, got {self.settle_time}")
        if not 0 <= self.max_tilt < math.pi / 2:
            raise ConfigError(f"PlanConfig.max_tilt must be in [0, pi/2) rad, got {self.max_tilt}")
        if not 0 <= self.table_clearance < BUTTON_HEIGHT - self.press_depth:
            raise ConfigError(f"PlanConfig.table_clearance must be in [0, {BUTTON_HEIGHT - self.press_depth:.4f}) m "
                              f"(the press height of the tool's underside), got {self.table_clearance}")
        if not isinstance(self.ik, IKConfig):
            raise ConfigError(f"PlanConfig.ik must be an IKConfig, got {type(self.ik).__name__}")


@dataclass(frozen=True)
class Plan:
    """Joint waypoints and their times, or why there are none.

    Attributes:
      ok: every waypoint was reached.
      reason: "" when ok, else ``unreachable``, ``collision`` or ``boundary``.
      detail: evidence (the failing waypoint, the IK error, the geoms in the way).
      qpos: (K, 6) arm joint waypoints [rad] (K >= 1 when ok).
      times: (K,) arrival time of each waypoint [s]; the first is ``settle_time``.
      press_index: index of the first waypoint below the cap's top.
      ik_error: largest position error over the waypoints [m].
      iterations: IK iterations spent.
      q_best: full qpos of the failed waypoint's most relaxed IK solution (to show what went wrong).
    """

    ok: bool
    reason: str = ""
    detail: str = ""
    qpos: np.ndarray | None = None
    times: np.ndarray | None = None
    press_index: int = -1
    ik_error: float = float("nan")
    iterations: int = 0
    q_best: np.ndarray | None = None


def hull_planes(hulls) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each convex hull (vertex array, tool frame [m]) as its facet planes: (normals (F, 3), offsets (F,))
    with n . x <= d inside."""
    import trimesh

    out = []
    for h in hulls:
        if len(h) < 4:
            continue
        m = trimesh.convex.convex_hull(np.asarray(h, dtype=float))
        n = np.asarray(m.face_normals)
        out.append((n, np.einsum("fj,fj->f", n, m.triangles[:, 0])))
    return out


def underside_at(planes: list[tuple[np.ndarray, np.ndarray]], point: tuple[float, float],
                 radius: float) -> float | None:
    """Lowest tool-frame z [m] of the convex hulls (``hull_planes``) above the centre of a disc (the
    button cap) around ``point`` (tool frame, [m]) and four points at half its radius; None where
    no hull is above any of them.

    The press is planned for this underside, not for the tool's lowest point anywhere: a decoded
    mesh's underside is not flat, and a tip a few millimetres above the lowest point elsewhere
    would otherwise stop short of pressing the cap.
    """
    r = 0.5 * radius
    xy = np.array(point) + np.array([[0.0, 0.0], [r, 0.0], [-r, 0.0], [0.0, r], [0.0, -r]])
    best = None
    for n, d in planes:
        down, up = n[:, 2] < -1e-9, n[:, 2] > 1e-9
        rhs = d[None, :] - xy @ n[:, :2].T  # (P, F): n_z z <= rhs on the vertical line over each point
        lo = (rhs[:, down] / n[down, 2]).max(axis=1)  # n_z < 0: z >= rhs / n_z
        hi = (rhs[:, up] / n[up, 2]).min(axis=1)
        side = ~(down | up)  # vertical facets bound the hull's footprint
        inside = (lo <= hi + 1e-9) & (rhs[:, side] >= -1e-9).all(axis=1)
        if inside.any():
            z = float(lo[inside].min())
            best = z if best is None else min(best, z)
    return best


def press_tilt(hulls, contact: tuple[float, float], under: float, cfg: PlanConfig) -> mink.SO3 | None:
    """The least tilt of the tool frame that lets its underside over the cap reach the press height.

    Held flat with its underside at ``under`` (tool-frame z [m]) over ``contact`` (tool frame) at
    the press height ``BUTTON_HEIGHT - press_depth``, a tool whose hulls (vertex arrays, tool
    frame [m]) reach lower elsewhere would go through the table. It is then turned about a
    horizontal axis through that underside point, raising the side of direction u by the angle
    alpha (a hull point w from it ends at z = sin(alpha) u . w + cos(alpha) w_z), for the least
    alpha on a 0.25 deg grid (72 directions) that keeps every hull ``table_clearance`` above the
    table. Returns that rotation (applied before the yaw), or None where the flat tool clears
    the table, or no tilt up to ``max_tilt`` does (the tool is then held flat).
    """
    w = np.concatenate([np.asarray(h, dtype=float) for h in hulls]) - [contact[0], contact[1], under]
    press = BUTTON_HEIGHT - cfg.press_depth
    if press + w[:, 2].min() >= cfg.table_clearance:
        return None
    phi = np.linspace(0.0, 2 * math.pi, 72, endpoint=False)
    u = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    along = u @ w[:, :2].T  # (directions, points)
    for alpha in np.arange(1, int(math.degrees(cfg.max_tilt) / 0.25 + 1e-9) + 1) * math.radians(0.25):
        lowest = (math.sin(alpha) * along + math.cos(alpha) * w[:, 2]).min(axis=1)
        best = int(np.argmax(lowest))
        if press + lowest[best] >= cfg.table_clearance:
            axis = np.array([math.sin(phi[best]), -math.cos(phi[best]), 0.0])  # raises the u side
            return mink.SO3.exp(alpha * axis)
    return None


def tool_targets(task: TaskSpec, pose: Pose, z_min: float, cfg: PlanConfig, tilt: mink.SO3 | None = None
                 ) -> tuple[list[mink.SE3], list[float], int]:
    """Tool-frame targets from the carry height down to the press; returns them, the world height
    [m] of the underside driven onto the cap at each, and the press index.

    ``z_min`` is the tool-frame z [m] of that underside (``underside_at``; the lowest point of a
    flat-bottomed tool): held flat it is at ``z - z_min`` in the world. ``tilt`` (``press_tilt``)
    turns the tool about that underside point, which stays over the target.
    """
    top = max([b.height for b in task.obstacles], default=0.0) + cfg.carry_clearance
    heights = list(np.arange(top, BUTTON_HEIGHT + 0.5 * cfg.descent_step, -cfg.descent_step))
    heights.append(BUTTON_HEIGHT + 0.002)  # just above the cap
    press_index = len(heights)
    heights.append(BUTTON_HEIGHT - cfg.press_depth)
    yaw = mink.SO3.from_z_radians(pose.theta)
    if tilt is None:
        origins = [np.array([pose.x, pose.y, h - z_min]) for h in heights]
        rot = yaw
    else:
        rot = yaw @ tilt
        point = np.array([*pose.contact, z_min])
        over = np.array([pose.x, pose.y, 0.0]) + yaw.apply(point * [1.0, 1.0, 0.0])  # the point, flat, at z = 0
        origins = [over + [0.0, 0.0, h] - rot.apply(point) for h in heights]
    return [mink.SE3.from_rotation_and_translation(rot, o) for o in origins], [float(h) for h in heights], \
        press_index


def plan_press(scene: Scene, task: TaskSpec, pose: Pose, z_min: float, cfg: PlanConfig = PlanConfig(),
               tilt: mink.SO3 | None = None) -> Plan:
    """Plans the carry, the lowering and the press for the tool at ``pose`` (``tool_targets``)."""
    ik = ToolIK(scene, cfg.ik)
    targets, heights, press_index = tool_targets(task, pose, z_min, cfg, tilt)
    q = ik.home.copy()
    waypoints, worst, total = [], 0.0, 0
    for k, target in enumerate(targets):
        iters = cfg.ik.max_iterations if k == 0 else max(cfg.ik.max_iterations // 4, 4)
        seeds = ik.seeds() if k == 0 else [q]
        for seed in seeds:  # the first waypoint is solved from several postures: IK is local
            q_new, pos_err, rot_err, n = ik.solve(target, seed, AVOID, iters)
            total += n
            ok = ik.reached(pos_err, rot_err) and not ik.touching(q_new, AVOID)
            if ok:
                break
        if not ok:
            reason, detail, q_best = _diagnose(ik, target, seeds, iters)
            return Plan(False, reason, f"waypoint {k} (tool underside at z = {heights[k]:.3f} m): {detail}; "
                        f"with all constraints the IK error was {pos_err * 1000:.1f} mm / "
                        f"{math.degrees(rot_err):.1f} deg",
                        ik_error=pos_err, iterations=total, q_best=q_best)
        waypoints.append(q_new[scene.arm_qpos].copy())
        worst = max(worst, pos_err)
        q = q_new
    qpos = np.array(waypoints)
    return Plan(True, qpos=qpos, times=_timing(qpos, targets, press_index, cfg), press_index=press_index,
                ik_error=worst, iterations=total)


def _diagnose(ik: ToolIK, target: mink.SE3, seeds: list[np.ndarray], iterations: int
              ) -> tuple[str, str, np.ndarray]:
    """Why a waypoint failed: relax the guard, then all collision avoidance (from each seed)."""
    for q in seeds:
        q_ng, pos, rot, _ = ik.solve(target, q, ("table", "obstacles"), iterations)
        if ik.reached(pos, rot) and not ik.touching(q_ng, ("table", "obstacles")):
            return BOUNDARY, "reachable only with the arm past the front boundary", q_ng
    best = None
    for q in seeds:
        q_free, pos, rot, _ = ik.solve(target, q, (), iterations)
        if best is None or pos < best[1]:
            best = (q_free, pos, rot)
        if ik.reached(pos, rot):
            break
    q_free, pos, rot = best
    if not ik.reached(pos, rot):
        return UNREACHABLE, (f"out of the arm's reach (best IK error {pos * 1000:.1f} mm / "
                             f"{math.degrees(rot):.1f} deg without collision avoidance)"), q_free
    hits = ik.touching(q_free, AVOID)
    if "guard" in hits and len(hits) == 1:
        return BOUNDARY, "reachable only with the arm past the front boundary", q_free
    names = ", ".join(sorted(hits)) or "its surroundings"
    return COLLISION, f"reachable only with the arm touching {names}", q_free


def _timing(qpos: np.ndarray, targets: list[mink.SE3], press_index: int, cfg: PlanConfig) -> np.ndarray:
    """Arrival times [s]: each segment at the tool speed, slowed to respect the joint speed limits."""
    times = [cfg.settle_time]
    for k in range(1, len(qpos)):
        dz = float(np.linalg.norm(targets[k].translation() - targets[k - 1].translation()))
        speed = cfg.press_speed if k >= press_index else cfg.descent_speed
        joint_time = float(np.max(np.abs(qpos[k] - qpos[k - 1]) / (cfg.speed_fraction * MAX_JOINT_SPEED)))
        times.append(times[-1] + max(dz / speed, joint_time, 0.05))
    return np.array(times)
