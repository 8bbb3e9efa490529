"""Differential IK for the tool frame with mink: configuration limits and arm collision avoidance.

The QP (mink, solver daqp) moves the tool frame towards a 6-D target while the arm keeps a margin
from the table, the obstacles and the boundary guard (``validate.scene`` groups). The tool is not
kept from anything: driving it into an obstacle is what the rollout must catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from validate.arm import HOME_QPOS
from validate.errors import ConfigError
from validate.scene import Scene

#: The IK stops when its error (position [m] + STALL_RADIUS x orientation [rad]) has not dropped by
#: STALL_GAIN [m] in STALL_ITERATIONS iterations; converging solves take 5-25 iterations.
STALL_RADIUS, STALL_GAIN, STALL_ITERATIONS = 0.2, 5e-4, 30
#: (joint_1, joint_6) offsets [rad] from ``HOME_QPOS`` of the IK start postures, tried in turn.
SEED_TURNS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (0.0, math.pi), (math.pi / 2, 0.0), (-math.pi / 2, 0.0), (0.0, math.pi / 2), (0.0, -math.pi / 2),
)
#: Collision groups the arm is kept from.
AVOID: tuple[str, ...] = ("table", "obstacles", "guard")


@dataclass(frozen=True)
class IKConfig:
    """IK tolerances, step control and collision margins.

    The damping, the margin ``min_distance`` and the position tolerance are set by hand: the
    damping taken 4 times smaller or larger, the margin halved or doubled and the tolerance halved
    change none of 100 val pairs' verdicts and at most 1 of 100 imagined tools'
    (``docs/benchmarks/robot_constants.json``).

    Attributes:
      position_tolerance [m], orientation_tolerance [rad]: a target counts as reached within both;
        the position tolerance is the issue's 5 mm. Iterations stop at a fifth of each.
      max_iterations: iterations for a first target (from ``HOME_QPOS``); warm-started targets
        get a quarter.
      gain: share of the tool-frame error each iteration removes; a full step (1.0) from the home
        posture overshot into singular postures for 4 of 8 random workspace targets, 0.5
        converged on all of them in 12-16 iterations.
      max_step: largest joint change per iteration [rad]; keeps steps within the linearisation
        of the collision limits.
      seeds: start postures tried for a first target (``SEED_TURNS``), at most 6.
      damping: Levenberg-Marquardt damping of the QP.
      posture_cost: pull towards the home posture (elbow up); small, as the arm has no
        redundancy for a 6-D target and a larger pull biases the solution.
      min_distance: smallest arm-to-obstacle/table/guard distance allowed [m].
      detection_distance: distance at which a collision pair enters the QP [m].
    """

    position_tolerance: float = 0.005
    orientation_tolerance: float = 0.02
    max_iterations: int = 300
    gain: float = 0.5
    max_step: float = 0.15
    seeds: int = 4
    damping: float = 1e-3
    posture_cost: float = 1e-3
    min_distance: float = 0.003
    detection_distance: float = 0.04

    def __post_init__(self) -> None:
        for name in ("position_tolerance", "orientation_tolerance", "max_step", "detection_distance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"IKConfig.{name} must be positive, got {getattr(self, name)}")
        if not 1 <= self.seeds <= len(SEED_TURNS):
            raise ConfigError(f"IKConfig.seeds must be in [1, {len(SEED_TURNS)}], got {self.seeds}")
        if not 0 < self.gain <= 1:
            raise ConfigError(f"IKConfig.gain must be in (0, 1], got {self.gain}")
        if self.max_iterations < 4:
            raise ConfigError(f"IKConfig.max_iterations must be >= 4, got {self.max_iterations}")
        if self.damping < 0 or self.posture_cost < 0 or self.min_distance < 0:
            raise ConfigError(f"IKConfig.damping, posture_cost and min_distance must be >= 0, got {self.damping}, "
                              f"{self.posture_cost}, {self.min_distance}")


class ToolIK:
    """mink IK for the tool frame of one scene, with optional collision groups."""

    def __init__(self, scene: Scene, cfg: IKConfig = IKConfig()) -> None:
        self.scene, self.cfg = scene, cfg
        model = scene.model
        self.configuration = mink.Configuration(model)
        self.frame = mink.FrameTask(scene.tool_site, "site", position_cost=1.0, orientation_cost=0.5,
                                    gain=cfg.gain)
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
               for group in AVOID if scene.geoms[group]},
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
                max_iterations = it  # stopped here: the iterations reported are those run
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
        return out[:self.cfg.seeds]

    def reached(self, pos_err: float, rot_err: float) -> bool:
        return pos_err <= self.cfg.position_tolerance and rot_err <= self.cfg.orientation_tolerance
