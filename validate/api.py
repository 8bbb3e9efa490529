"""Validate one tool on one task: mesh intake, CoACD hulls, JACO scene, mink plan, MuJoCo rollout, verdict."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from sim.specs import Pose, TaskSpec
from validate.errors import ConfigError
from validate.grasp import GraspConfig, choose_grasp, footprint_of_hulls
from validate.hulls import HullConfig, convex_hulls
from validate.intake import IntakeConfig, intake
from validate.plan import Plan, PlanConfig, hull_planes, plan_press, press_tilt, underside_at
from validate.poses import PoseSearchConfig, ranked_poses
from validate.rollout import RolloutConfig, RolloutResult, rollout
from validate.scene import Scene, SceneConfig, build_scene
from validate.verdict import BOUNDARY, SUCCESS, SimVerdict
from validate.video import VideoConfig, VideoRecorder


@dataclass(frozen=True)
class ValidateConfig:
    """Every component's config; each validates itself."""

    intake: IntakeConfig = field(default_factory=IntakeConfig)
    hulls: HullConfig = field(default_factory=HullConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    search: PoseSearchConfig = field(default_factory=PoseSearchConfig)
    video: VideoConfig = field(default_factory=VideoConfig)

    def __post_init__(self) -> None:
        expected = {"intake": IntakeConfig, "hulls": HullConfig, "grasp": GraspConfig, "scene": SceneConfig,
                    "plan": PlanConfig, "rollout": RolloutConfig, "search": PoseSearchConfig, "video": VideoConfig}
        for name, cls in expected.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"ValidateConfig.{name} must be a {cls.__name__}, got "
                                  f"{type(getattr(self, name)).__name__}")


@dataclass
class _Attempt:
    pose: Pose
    plan: Plan
    result: RolloutResult | None
    setback: float
    tilt: float = 0.0  # [rad], press_tilt's angle

    @property
    def reason(self) -> str:
        return self.plan.reason if self.result is None else self.result.reason

    @property
    def detail(self) -> str:
        return self.plan.detail if self.result is None else self.result.detail


def run_tool(task: TaskSpec, mesh: Any, pose: Pose | None = None, cfg: ValidateConfig = ValidateConfig(),
             video: str | None = None, footprint: Polygon | None = None) -> SimVerdict:
    """Validates a tool mesh (tool frame, metres; see ``validate.intake.load_mesh``) on ``task``.

    Args:
      task: the task.
      mesh: a trimesh, an OBJ/STL/PLY path, or (vertices, faces).
      pose: the planar pose to try, typically the 2D check's proving pose; None searches the
        2D check's pose set (``validate.poses``).
      cfg: the configs of every stage.
      video: write the reported attempt's rollout to this MP4 path (when that fails, the verdict
        has no video and a note goes to stderr).
      footprint: the tool's top-down polygon for the pose search (default: from the hulls).

    Returns:
      The verdict of the first successful attempt, else of the first attempt.

    Raises:
      MeshError: the mesh is empty, non-finite, degenerate, or CoACD failed on it.
      SceneError: the scene did not compile.
    """
    clock = _Clock()
    tool = intake(mesh, cfg.intake)
    clock.lap("intake")
    hulls = convex_hulls(tool, cfg.hulls)
    clock.lap("hulls")
    fp = footprint if footprint is not None else footprint_of_hulls(hulls.parts)
    z_min = float(min(p[:, 2].min() for p in hulls.parts))
    hull = (hulls.parts, hull_planes(hulls.parts))
    scene = build_scene(task, hulls.parts, tool.mesh, cfg.scene)
    clock.lap("scene")
    attempts = [] if pose is None else [_attempt(scene, task, fp, pose, z_min, hull, cfg, clock)]
    if pose is None or (cfg.search.retry_given_pose and attempts[0].reason != SUCCESS):
        # the ranked pose set is computed only when needed: it costs about 0.3 s (4,900 placements)
        need = cfg.grasp.boundary_clearance + cfg.grasp.inset
        ranked = ranked_poses(task, fp, need, cfg.search.attempts - len(attempts), cfg.search.min_spacing,
                              tried=(pose,) if pose is not None else ())
        clock.lap("search")
        for p in ranked:
            attempts.append(_attempt(scene, task, fp, p, z_min, hull, cfg, clock))
            if attempts[-1].reason == SUCCESS:
                break
    if not attempts:
        return SimVerdict(False, "unreachable", "the tool footprint gives no pose on the target", None,
                          clock.stats)
    chosen = attempts[-1] if attempts[-1].reason == SUCCESS else attempts[0]
    stats = {**clock.stats, "attempts": float(len(attempts)), "hulls": float(len(hulls.parts)),
             "hull_cache_hit": float(hulls.cached), "grasp_setback": chosen.setback,
             "press_tilt_deg": math.degrees(chosen.tilt),
             "ik_error": chosen.plan.ik_error, "ik_iterations": float(chosen.plan.iterations)}
    if chosen.result is not None:
        stats.update(press_depth=chosen.result.press_depth, sim_time=chosen.result.sim_time,
                     tracking_error=chosen.result.tracking_error)
    detail = chosen.detail
    if len(attempts) > 1 and chosen.reason != SUCCESS:
        detail += "; other poses: " + ", ".join(a.reason for a in attempts[1:])
    elif len(attempts) > 1:  # a success at a later pose says so: the pose it reports is not the one given
        before = [a.reason for a in attempts[:-1]]
        ranked_before = len(before) - (pose is not None)
        which = " and ".join(([] if pose is None else ["the given pose"])
                             + ([f"{ranked_before} ranked pose{'s' * (ranked_before > 1)}"] if ranked_before else []))
        detail += f"; at pose {len(attempts)} tried: {which} failed ({', '.join(before)})"
    path = None
    if video:
        try:
            path = _record(scene, task, fp, chosen, z_min, cfg, video)
        except Exception as exc:  # noqa: BLE001 - a video is a by-product: the verdict stands without it
            print(f"toolsynth validate: no video {video}: {type(exc).__name__}: {exc}", file=sys.stderr)
    stats["total"] = clock.total()
    return SimVerdict(chosen.reason == SUCCESS, chosen.reason, detail, chosen.pose, stats, path)


def example_video(key: str, task: TaskSpec, mesh: Any, pose: Pose | None, cfg: ValidateConfig, path: str,
                  footprint: Polygon | None = None, frames: bool = False) -> str | None:
    """Runs a tool again with a recorder for a report's video (the physics is deterministic, so the
    verdict is the report's) and, with ``frames``, writes its first and last frames as PNGs. Returns
    the video's path, or None with a note on stderr when anything fails: a video is a by-product,
    never worth losing a finished report over."""
    from validate.video import first_last_png

    try:
        v = run_tool(task, mesh, pose, cfg, video=path, footprint=footprint)
        if frames and v.video:
            first_last_png(v.video)
    except Exception as exc:  # noqa: BLE001 - see above
        print(f"toolsynth validate: no video for {key}: {exc}", file=sys.stderr)
        return None
    return v.video


def _attempt(scene: Scene, task: TaskSpec, fp: Polygon, pose: Pose, z_min: float, hull, cfg: ValidateConfig,
             clock: _Clock) -> _Attempt:
    """One pose: grasp, plan and rollout. ``hull``: the hulls' vertex arrays and their planes
    (``hull_planes``). A tool that ``press_tilt`` tilts and that fails tilted is tried flat as well
    (it may rest on the table and still press), and the flat attempt is kept if it succeeds."""
    grasp = choose_grasp(fp, pose, task.boundary_y, z_min, cfg.scene.arm.base_xy, cfg.scene.arm.finger_close,
                         cfg.grasp)
    scene.set_grasp(grasp)
    if grasp.setback <= 0:  # no part of the tool behind y_b: the hand would have to cross it
        plan = Plan(False, BOUNDARY, f"no part of the tool at this pose lies behind the boundary for the hand "
                    f"(its rearmost grasp point is {-grasp.setback * 1000:.0f} mm in front of y_b)")
        clock.lap("plan")
        return _Attempt(pose, plan, None, grasp.setback)
    parts, planes = hull
    under = underside_at(planes, pose.contact, task.target_radius)
    under = z_min if under is None else under
    tilt = press_tilt(parts, pose.contact, under, cfg.plan)
    first = None
    for t in [tilt] if tilt is None else [tilt, None]:
        plan = plan_press(scene, task, pose, under, cfg.plan, t)
        clock.lap("plan")
        result = rollout(scene, plan, cfg.rollout) if plan.ok else None
        clock.lap("rollout")
        attempt = _Attempt(pose, plan, result, grasp.setback, 0.0 if t is None else float(np.linalg.norm(t.log())))
        if attempt.reason == SUCCESS:
            return attempt
        first = first or attempt
    return first


def _record(scene: Scene, task: TaskSpec, fp: Polygon, attempt: _Attempt, z_min: float, cfg: ValidateConfig,
            path: str) -> str:
    """Renders the attempt again (the physics is deterministic) with a video recorder attached."""
    grasp = choose_grasp(fp, attempt.pose, task.boundary_y, z_min, cfg.scene.arm.base_xy,
                         cfg.scene.arm.finger_close, cfg.grasp)
    scene.set_grasp(grasp)
    recorder = VideoRecorder(scene, cfg.scene.video_size, cfg.video)
    try:
        if attempt.plan.ok:
            rollout(scene, attempt.plan, cfg.rollout, on_step=recorder)
        else:
            q = attempt.plan.q_best if attempt.plan.q_best is not None else scene.model.qpos0
            recorder.still(np.asarray(q))
        text = f"{attempt.reason}: {attempt.detail}"
        return recorder.write(path, text, attempt.reason == SUCCESS)
    finally:
        recorder.close()


class _Clock:
    """Wall-clock laps [s] per stage, summed over attempts."""

    def __init__(self) -> None:
        self._start = self._last = time.perf_counter()
        self.stats: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.stats[f"t_{name}"] = self.stats.get(f"t_{name}", 0.0) + now - self._last
        self._last = now

    def total(self) -> float:
        return time.perf_counter() - self._start
