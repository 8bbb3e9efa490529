"""Planning with mink: joint waypoints that carry the tool above its planar pose and lower it onto the button.

Every waypoint is a full 6-D target for the tool frame (flat, yaw ``theta``, the contact point over
the target) solved by differential IK (mink, QP solver daqp) with the arm's configuration limits
and collision avoidance between the arm and the table, the obstacles and the boundary guard. The
tool itself is not kept from the obstacles: driving it into one is what the rollout must catch.

A waypoint IK fails to converge for one of three reasons, found by relaxing the constraints in
turn from the last good configuration: reachable without the guard (``boundary``), reachable
without any collision avoidance (``collision``: the arm would hit the table or an obstacle), or
not reachable at all (``unreachable``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from models.world import BUTTON_HEIGHT
from sim.specs import Pose, TaskSpec
from validate.arm import HOME_QPOS, MAX_JOINT_SPEED
from validate.errors import ConfigError
from validate.scene import Scene
from validate.verdict import BOUNDARY, COLLISION, UNREACHABLE


#: The IK stops when its error (position [m] + STALL_RADIUS x orientation [rad]) has not dropped by
#: STALL_GAIN [m] in STALL_ITERATIONS iterations; converging solves take 5-25 iterations.
STALL_RADIUS, STALL_GAIN, STALL_ITERATIONS = 0.2, 5e-4, 30
#: (joint_1, joint_6) offsets [rad] from ``HOME_QPOS`` of the IK start postures, tried in turn.
SEED_TURNS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (0.0, math.pi), (math.pi / 2, 0.0), (-math.pi / 2, 0.0), (0.0, math.pi / 2), (0.0, -math.pi / 2),
)


@dataclass(frozen=True)
class PlanConfig:
    """Waypoints, speeds and IK tolerances.

    Attributes:
      carry_clearance: tool underside above the tallest obstacle while carried [m].
      press_depth: how far below the cap's top the tool's underside is driven [m]; the cap
        travels 9.6 mm (``models.world``: 0.8 x BUTTON_HEIGHT).
      descent_step: spacing of the lowering waypoints [m].
      descent_speed, press_speed: tool speeds while lowering and pressing [m/s].
      speed_fraction: share of the JACO's peak joint speeds a segment may use.
      settle_time, hold_time: pause before lowering, and on the button [s].
      position_tolerance [m], orientation_tolerance [rad]: a waypoint counts as reached
        within both; the position tolerance is the issue's 5 mm.
      max_iterations: IK iterations for the first waypoint (from ``HOME_QPOS``); later ones,
        warm-started from the previous waypoint, get a quarter.
      ik_gain: share of the tool-frame error each IK iteration removes; a full step (1.0) from
        the home posture overshoots into singular postures for about half of the targets
        (measured on random workspace poses), 0.5 converges in 12-16 iterations.
      max_step: largest joint change per IK iteration [rad].
      ik_seeds: start postures tried for the first waypoint (``SEED_TURNS``), at most 6.
      damping: Levenberg-Marquardt damping of the IK QP.
      posture_cost: pull towards the home posture, which keeps the elbow up.
      min_distance: smallest arm-to-obstacle/table/guard distance the IK allows [m].
      detection_distance: distance at which a collision pair enters the QP [m].
    """

    carry_clearance: float = 0.05
    press_depth: float = 0.007
    descent_step: float = 0.03
    descent_speed: float = 0.12
    press_speed: float = 0.03
    speed_fraction: float = 0.8
    settle_time: float = 0.2
    hold_time: float = 0.3
    position_tolerance: float = 0.005
    orientation_tolerance: float = 0.02
    max_iterations: int = 300
    ik_gain: float = 0.5
    max_step: float = 0.15
    ik_seeds: int = 4
    damping: float = 1e-3
    posture_cost: float = 1e-3
    min_distance: float = 0.003
    detection_distance: float = 0.04

    def __post_init__(self) -> None:
        if not 0 < self.press_depth < 0.8 * BUTTON_HEIGHT:
            raise ConfigError(f"PlanConfig.press_depth must be in (0, {0.8 * BUTTON_HEIGHT:.4f}) m (the cap's "
                              f"travel), got {self.press_depth}")
        for name in ("carry_clearance", "descent_step", "descent_speed", "press_speed", "position_tolerance",
                     "orientation_tolerance", "detection_distance", "max_step"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PlanConfig.{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.speed_fraction <= 1:
            raise ConfigError(f"PlanConfig.speed_fraction must be in (0, 1], got {self.speed_fraction}")
        if not 1 <= self.ik_seeds <= len(SEED_TURNS):
            raise ConfigError(f"PlanConfig.ik_seeds must be in [1, {len(SEED_TURNS)}], got {self.ik_seeds}")
        if not 0 < self.ik_gain <= 1:
            raise ConfigError(f"PlanConfig.ik_gain must be in (0, 1], got {self.ik_gain}")
        if self.max_iterations < 4:
            raise ConfigError(f"PlanConfig.max_iterations must be >= 4, got {self.max_iterations}")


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


class ToolIK:
    """mink IK for the tool frame of one scene, with optional collision groups."""

    def __init__(self, scene: Scene, cfg: PlanConfig) -> None:
        self.scene, self.cfg = scene, cfg
        model = scene.model
        self.configuration = mink.Configuration(model)
        self.frame = mink.FrameTask(scene.tool_site, "site", position_cost=1.0, orientation_cost=0.5,
                                    gain=cfg.ik_gain)
        cost = np.zeros(model.nv)
        cost[scene.arm_dof] = cfg.posture_cost
        self.posture = mink.PostureTask(model, cost=cost)
        home = model.qpos0.copy()
        home[scene.arm_qpos] = HOME_QPOS
        self.home = home
        self._check_data = mujoco.MjData(model)
        self.posture.set_target(home)
        arm = sorted(scene.geoms["arm"])
        self._limits = {
            "configuration": mink.ConfigurationLimit(model),
            **{group: mink.CollisionAvoidanceLimit(model, [(arm, sorted(scene.geoms[group]))],
                                                   minimum_distance_from_collisions=cfg.min_distance,
                                                   collision_detection_distance=cfg.detection_distance)
               for group in ("table", "obstacles", "guard") if scene.geoms[group]},
        }

    def solve(self, target: mink.SE3, q0: np.ndarray, avoid: tuple[str, ...], max_iterations: int
              ) -> tuple[np.ndarray, float, float, int]:
        """Iterates IK from ``q0`` (full qpos) towards ``target``; returns (qpos, position error [m],
        orientation error [rad], iterations)."""
        cfg, conf = self.cfg, self.configuration
        limits = [self._limits["configuration"]] + [self._limits[g] for g in avoid if g in self._limits]
        conf.update(q0.copy())
        self.frame.set_target(target)
        button = self.scene.button_qpos
        best, best_it = np.inf, 0
        for it in range(1, max_iterations + 1):
            err = self.frame.compute_error(conf)
            pos, rot = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if pos < 0.2 * cfg.position_tolerance and rot < 0.2 * cfg.orientation_tolerance:
                return conf.q.copy(), pos, rot, it
            if pos + STALL_RADIUS * rot < best - STALL_GAIN:
                best, best_it = pos + STALL_RADIUS * rot, it
            elif it - best_it > STALL_ITERATIONS:  # no progress: a limit or a local minimum holds it
                return conf.q.copy(), pos, rot, it
            try:
                # dt = 1: the QP's unknown is the joint displacement, and mink's collision limit bounds
                # it by gain * (distance - margin) / dt, a displacement only when dt is 1.
                step = mink.solve_ik(conf, [self.frame, self.posture], 1.0, "daqp", damping=cfg.damping,
                                     limits=limits)
            except mink.NoSolutionFound:
                break
            largest = float(np.abs(step).max())
            if largest > cfg.max_step:
                step *= cfg.max_step / largest
            q = conf.integrate(step, 1.0)
            q[button] = 0.0
            conf.update(q)
        err = self.frame.compute_error(conf)
        return conf.q.copy(), float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])), max_iterations

    def touching(self, qpos: np.ndarray, groups: tuple[str, ...]) -> set[str]:
        """The groups among ``groups`` that an arm geom touches or penetrates at ``qpos``.

        The linearised collision limit can be stepped over when a joint turns far in one iteration,
        so every solution is checked with exact distances.
        """
        model, data = self.scene.model, self._check_data
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        fromto = np.empty(6)
        hit = set()
        for group in groups:
            # a small distmax: mj_geomDistance's result is only exact within it
            if any(mujoco.mj_geomDistance(model, data, a, b, 0.01, fromto) <= 0.0
                   for a in self.scene.geoms["arm"] for b in self.scene.geoms[group]):
                hit.add(group)
        return hit

    def seeds(self) -> list[np.ndarray]:
        """Start postures for a first waypoint: home, then home with the base and the wrist turned
        (``SEED_TURNS``)."""
        out = []
        for base_turn, wrist_turn in SEED_TURNS:
            q = self.home.copy()
            q[self.scene.arm_qpos[0]] += base_turn
            q[self.scene.arm_qpos[5]] += wrist_turn
            out.append(q)
        return out[:self.cfg.ik_seeds]

    def reached(self, pos_err: float, rot_err: float) -> bool:
        return pos_err <= self.cfg.position_tolerance and rot_err <= self.cfg.orientation_tolerance


def tool_targets(task: TaskSpec, pose: Pose, z_min: float, cfg: PlanConfig) -> tuple[list[mink.SE3], int]:
    """Tool-frame targets from the carry height down to the press; returns them and the press index.

    ``z_min`` is the tool's lowest tool-frame z [m]: its underside is at ``z - z_min`` in the world.
    """
    top = max([b.height for b in task.obstacles], default=0.0) + cfg.carry_clearance
    heights = list(np.arange(top, BUTTON_HEIGHT + 0.5 * cfg.descent_step, -cfg.descent_step))
    heights.append(BUTTON_HEIGHT + 0.002)  # just above the cap
    press_index = len(heights)
    heights.append(BUTTON_HEIGHT - cfg.press_depth)
    rot = mink.SO3.from_z_radians(pose.theta)
    return [mink.SE3.from_rotation_and_translation(rot, np.array([pose.x, pose.y, h - z_min])) for h in heights], \
        press_index


def plan_press(scene: Scene, task: TaskSpec, pose: Pose, z_min: float, cfg: PlanConfig = PlanConfig()) -> Plan:
    """Plans the carry, the lowering and the press for the tool at ``pose``."""
    ik = ToolIK(scene, cfg)
    targets, press_index = tool_targets(task, pose, z_min, cfg)
    avoid = ("table", "obstacles", "guard")
    q = ik.home.copy()
    waypoints, worst, total = [], 0.0, 0
    for k, target in enumerate(targets):
        iters = cfg.max_iterations if k == 0 else max(cfg.max_iterations // 4, 4)
        seeds = ik.seeds() if k == 0 else [q]
        for seed in seeds:  # the first waypoint is solved from several postures: IK is local
            q_new, pos_err, rot_err, n = ik.solve(target, seed, avoid, iters)
            total += n
            ok = ik.reached(pos_err, rot_err) and not ik.touching(q_new, avoid)
            if ok:
                break
        if not ok:
            reason, detail, q_best = _diagnose(ik, target, seeds, iters)
            height = target.translation()[2] + z_min
            return Plan(False, reason, f"waypoint {k} (tool underside at z = {height:.3f} m): {detail}; "
                        f"with all constraints the IK error was {pos_err * 1000:.1f} mm / {math.degrees(rot_err):.1f} deg",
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
    hits = ik.touching(q_free, ("table", "obstacles", "guard"))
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
