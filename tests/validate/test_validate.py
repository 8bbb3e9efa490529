"""Robot-in-the-loop validation with the real JACO, mink, CoACD and MuJoCo (no mocks)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from concurrent.futures import Executor, Future

import mujoco
import numpy as np
import pytest
import trimesh

from models.tools import tool_mesh
from models.world import BUTTON_HEIGHT
from sim.specs import Box, Pose, TaskSpec, ToolSpec
from validate import (
    BatchItem,
    CrossRow,
    MeshError,
    SimVerdict,
    ValidateConfig,
    cli_main,
    run_batch,
    run_tool,
    write_report,
)
from validate.grasp import choose_grasp, footprint_of_hulls
from validate.hulls import HullConfig, convex_hulls, mesh_key
from validate.ik import ToolIK
from validate.intake import IntakeConfig, intake
from validate.plan import PlanConfig, hull_planes, press_tilt, tool_targets, underside_at
from validate.scene import build_scene

STICK = ToolSpec("stick", 0.45, 0.03, 0.02)
SHORT = ToolSpec("stick", 0.15, 0.03, 0.02)
HOOK = ToolSpec("hook", 0.40, 0.03, 0.02, 0.15, "right")


def pose_at(task: TaskSpec, contact: tuple[float, float], theta: float) -> Pose:
    """The pose that puts tool-frame ``contact`` on the target at yaw ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    return Pose(task.target[0] - (c * contact[0] - s * contact[1]),
                task.target[1] - (s * contact[0] + c * contact[1]), theta, contact)


@pytest.fixture(scope="module")
def cfg(tmp_path_factory) -> ValidateConfig:
    return ValidateConfig(hulls=HullConfig(cache_dir=str(tmp_path_factory.mktemp("coacd"))))


def _grasped_stick(cfg: ValidateConfig, task: TaskSpec, visual: bool = True):
    """(pose, hulls, z_min, scene): the stick on ``task`` at its contact (0, 0.2), 0.3 rad, grasped."""
    pose = pose_at(task, (0.0, 0.2), 0.3)
    tool = intake(tool_mesh(STICK))
    hulls = convex_hulls(tool, cfg.hulls)
    z_min = float(min(p[:, 2].min() for p in hulls.parts))
    scene = build_scene(task, hulls.parts, tool.mesh if visual else None, cfg.scene)
    scene.set_grasp(choose_grasp(footprint_of_hulls(hulls.parts), pose, task.boundary_y, z_min,
                                 cfg.scene.arm.base_xy, cfg.scene.arm.finger_close, cfg.grasp))
    return pose, hulls, z_min, scene


def test_ik_reaches_a_reachable_site_within_5mm(cfg):
    task = TaskSpec("A", (0.1, 0.3))
    pose, _, z_min, scene = _grasped_stick(cfg, task)
    ik = ToolIK(scene)
    target = tool_targets(task, pose, z_min, PlanConfig())[0][0]
    q, _, _, _ = ik.solve(target, ik.seeds()[0], ("table", "obstacles", "guard"), 300)
    data = mujoco.MjData(scene.model)  # independent forward kinematics
    data.qpos[:] = q
    mujoco.mj_kinematics(scene.model, data)
    assert np.linalg.norm(data.site_xpos[scene.tool_site] - target.translation()) < 0.005
    assert np.allclose(data.site_xmat[scene.tool_site].reshape(3, 3), target.rotation().as_matrix(), atol=0.02)
    contact_world = data.site_xpos[scene.tool_site][:2] + data.site_xmat[scene.tool_site].reshape(3, 3)[:2, :2] @ \
        np.asarray(pose.contact)
    assert np.linalg.norm(contact_world - np.asarray(task.target)) < 0.005


def test_press_is_detected_by_the_sprung_button(cfg):
    task = TaskSpec("A", (0.1, 0.25))
    pose = pose_at(task, (0.0, 0.2), 0.3)
    verdict = run_tool(task, tool_mesh(STICK), pose, cfg)
    assert verdict.success and verdict.reason == "success", verdict.detail
    assert verdict.stats["press_depth"] >= cfg.rollout.press_threshold
    assert verdict.stats["ik_error"] < 0.005
    # Driving the tool onto the cap but only 2 mm deep does not count: the joint must travel 4 mm.
    shallow = ValidateConfig(hulls=cfg.hulls, plan=PlanConfig(press_depth=0.002))
    touched = run_tool(task, tool_mesh(STICK), pose, shallow)
    assert touched.reason == "not-pressed", touched.detail
    assert 0.0 < touched.stats["press_depth"] < cfg.rollout.press_threshold


@pytest.mark.parametrize("boundary_y", [-0.3, 0.25])
def test_the_arm_stands_behind_the_boundary_wherever_it_is(cfg, boundary_y):
    """A task moved in y with its boundary (as ``imagine --task-image`` may read one) is the same task."""
    task = TaskSpec("A", (0.1, boundary_y + 0.25), boundary_y=boundary_y)
    verdict = run_tool(task, tool_mesh(STICK), pose_at(task, (0.0, 0.2), 0.3), cfg)
    assert verdict.success, verdict.detail
    scene = build_scene(task, convex_hulls(intake(tool_mesh(STICK)), cfg.hulls).parts, None, cfg.scene)
    base = scene.model.body("jaco_arm/").pos  # the frame the arm is attached at
    assert base[1] == pytest.approx(boundary_y + cfg.scene.arm.base_xy[1])


def test_a_video_that_cannot_be_written_keeps_the_verdict(cfg, tmp_path, capsys):
    task = TaskSpec("A", (0.1, 0.25))
    (tmp_path / "a-file").write_text("")
    video = tmp_path / "a-file" / "rollout.mp4"  # under a file: no video can be written there
    verdict = run_tool(task, tool_mesh(STICK), pose_at(task, (0.0, 0.2), 0.3), cfg, video=str(video))
    assert verdict.success and verdict.video is None, verdict.detail
    assert f"no video {video}" in capsys.readouterr().err


def test_underside_over_the_cap_is_that_of_the_hull_above_it():
    shaft = trimesh.creation.box((0.03, 0.4, 0.02)).vertices  # z in [-0.01, 0.01]
    keel = trimesh.creation.box((0.03, 0.05, 0.02)).vertices + [0.0, -0.15, -0.004]  # 4 mm lower at the back
    planes = hull_planes([shaft, keel])
    assert underside_at(planes, (0.0, 0.15), 0.015) == pytest.approx(-0.01)
    assert underside_at(planes, (0.0, -0.15), 0.015) == pytest.approx(-0.014)
    assert underside_at(planes, (0.0, 0.5), 0.015) is None  # no tool over the cap
    assert underside_at(planes, (0.02, 0.15), 0.015) == pytest.approx(-0.01)  # a sample at r/2 is inside


def test_tip_above_the_lowest_point_still_presses(cfg):
    # A stick with a keel 3.5 mm deeper at its back: planned for the lowest point anywhere, the tip
    # would stop 3.5 mm short and move the cap 3.5 mm, under the 4 mm threshold.
    task = TaskSpec("A", (0.1, 0.25))
    keel = trimesh.creation.box((0.03, 0.05, 0.02))
    keel.apply_translation([0.0, -0.15, -0.0035])
    tool = trimesh.util.concatenate([tool_mesh(STICK), keel])
    verdict = run_tool(task, tool, pose_at(task, (0.0, 0.2), 0.3), cfg)
    assert verdict.success, verdict.detail
    assert verdict.stats["press_depth"] >= cfg.rollout.press_threshold


def test_press_tilt_lifts_every_hull_clear_of_the_table_by_the_least_angle():
    cfg = PlanConfig()
    shaft = trimesh.creation.box((0.03, 0.4, 0.02)).vertices  # underside z = -0.01 over the tip at y = 0.15
    keel = trimesh.creation.box((0.03, 0.05, 0.02)).vertices + [0.0, -0.15, -0.012]  # 12 mm lower at the back
    assert press_tilt([shaft], (0.0, 0.15), -0.01, cfg) is None  # flat: nothing goes lower
    tilt = press_tilt([shaft, keel], (0.0, 0.15), -0.01, cfg)
    assert tilt is not None
    # the keel's far corner, 0.325 m behind the tip, must rise by 12 mm + clearance - press height
    press_height = BUTTON_HEIGHT - cfg.press_depth
    need = math.asin((0.012 + cfg.table_clearance - press_height) / 0.325)
    angle = np.linalg.norm(tilt.log())
    assert need <= angle < need + math.radians(0.5)
    assert press_tilt([shaft, keel], (0.0, 0.15), -0.01, PlanConfig(max_tilt=0.0)) is None
    # where the plan puts the tilted tool: its underside point over the cap on the target at every
    # waypoint's height, and every hull vertex clear of the table at the press
    task = TaskSpec("A", (0.1, 0.3))
    targets, heights, press = tool_targets(task, pose_at(task, (0.0, 0.15), 0.7), -0.01, cfg, tilt)
    for target, h in zip(targets, heights):
        assert target.apply(np.array([0.0, 0.15, -0.01])) == pytest.approx([*task.target, h], abs=1e-12)
    assert heights[press] == pytest.approx(press_height)
    lowest = min(targets[press].apply(v)[2] for v in np.concatenate([shaft, keel]))
    assert cfg.table_clearance - 1e-12 <= lowest < cfg.table_clearance + 0.002


def test_a_tool_too_deep_behind_its_tip_presses_tilted_not_flat(cfg):
    # Its keel 12 mm deeper than the tip: held flat, the keel lands on the table with the tip
    # level with the cap's top, so the cap hardly moves; tilted by about 2 deg, the tip presses it.
    task = TaskSpec("A", (0.1, 0.25))
    keel = trimesh.creation.box((0.03, 0.05, 0.02))
    keel.apply_translation([0.0, -0.15, -0.012])
    tool = trimesh.util.concatenate([tool_mesh(STICK), keel])
    pose = pose_at(task, (0.0, 0.2), 0.3)
    flat = run_tool(task, tool, pose, dataclasses.replace(cfg, plan=PlanConfig(max_tilt=0.0)))
    assert flat.reason == "not-pressed", flat.detail
    tilted = run_tool(task, tool, pose, cfg)
    assert tilted.success, tilted.detail
    assert tilted.stats["attempts"] == 1 and 1.0 < tilted.stats["press_tilt_deg"] < 3.0


def test_tool_driven_into_an_obstacle_is_a_collision(cfg):
    task = TaskSpec("A", (0.1, 0.25), (Box(0.1, 0.1, 0.04, 0.03),))  # a box under the stick's shaft
    verdict = run_tool(task, tool_mesh(STICK), pose_at(task, (0.0, 0.2), 0.0), cfg)
    assert verdict.reason == "collision", verdict.detail
    assert "obstacle0" in verdict.detail and "tool_hull" in verdict.detail


def test_target_out_of_reach_is_unreachable(cfg):
    task = TaskSpec("A", (0.0, 0.3))
    far = Pose(1.1, 0.1, 0.0, (0.0, 0.2))  # the tool held 1.1 m to the side: the grasp 1.2 m from the base
    verdict = run_tool(task, tool_mesh(STICK), far, cfg)
    assert verdict.reason == "unreachable", verdict.detail


def test_a_success_at_a_later_pose_says_the_given_one_failed(cfg):
    from validate.poses import PoseSearchConfig

    task = TaskSpec("A", (0.0, 0.25))
    retry = dataclasses.replace(cfg, search=PoseSearchConfig(retry_given_pose=True))
    verdict = run_tool(task, tool_mesh(STICK), Pose(5.0, 0.0, 0.0), retry)  # 5 m off the table
    assert verdict.success and verdict.pose != Pose(5.0, 0.0, 0.0)
    assert "at pose 2 tried: the given pose failed (unreachable)" in verdict.detail, verdict.detail


def test_ranked_poses_differ_from_the_pose_already_tried():
    from models.tools import footprint
    from validate.poses import ranked_poses

    task = TaskSpec("C", (0.0, 0.3), (Box(0.0, 0.22, 0.12, 0.02),))
    fp = footprint(HOOK)
    best = ranked_poses(task, fp, 0.06, 3)
    assert len(best) == 3
    after = ranked_poses(task, fp, 0.06, 2, tried=(best[0],))
    assert len(after) == 2 and best[0] not in after
    assert after[0] not in best  # a neighbour of the tried pose, which spacing would have kept out
    again = dataclasses.replace(best[0], x=best[0].x + 1e-12)  # the same pose but for rounding
    assert again != best[0] and ranked_poses(task, fp, 0.06, 2, tried=(again,)) == after


def test_plan_needing_the_arm_past_the_boundary_is_boundary(cfg):
    # 2D-feasible (4 cm of tool behind y_b), but the 5 cm-radius hand cannot hold it behind the line.
    task = TaskSpec("A", (0.0, 0.10))
    verdict = run_tool(task, tool_mesh(SHORT), pose_at(task, (0.0, 0.07), 0.0), cfg)
    assert verdict.reason == "boundary", verdict.detail
    assert 0 < verdict.stats["grasp_setback"] < cfg.grasp.boundary_clearance


def test_guard_stops_the_arm_only(cfg):
    task = TaskSpec("A", (0.0, 0.3), (Box(0.2, 0.3, 0.05, 0.05),))
    tool = intake(tool_mesh(HOOK))
    scene = build_scene(task, convex_hulls(tool, cfg.hulls).parts, tool.mesh, cfg.scene)
    m = scene.model

    def collide(a: int, b: int) -> bool:
        return bool(m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a])

    guard = next(iter(scene.geoms["guard"]))
    assert all(collide(guard, g) for g in scene.geoms["arm"])
    assert not any(collide(guard, g) for g in scene.geoms["tool"] | scene.geoms["obstacles"] | scene.geoms["table"])
    cap = next(iter(scene.geoms["button"]))
    assert all(collide(cap, g) for g in scene.geoms["tool"]) and not collide(cap, next(iter(scene.geoms["table"])))
    # At rest the preloaded button neither sags nor lifts off its hard stop: only a push presses it.
    data = mujoco.MjData(m)
    data.qpos[scene.arm_qpos] = (0.0, 3.6, 1.2, 0.0, 4.2, 0.0)
    for _ in range(200):
        mujoco.mj_step(m, data)
    assert 0.0 <= data.qpos[scene.button_qpos] < 2e-4


def test_hook_keeps_its_inner_corner_and_the_cache_hits(cfg):
    tool = intake(tool_mesh(HOOK))
    first = convex_hulls(tool, cfg.hulls)
    again = convex_hulls(intake(tool_mesh(HOOK)), cfg.hulls)
    assert len(first.parts) >= 2  # one hull would fill the corner between handle and hook
    assert again.cached and again.key == first.key
    assert all(np.array_equal(a, b) for a, b in zip(first.parts, again.parts))
    assert first.volume == pytest.approx(tool.mesh.volume, rel=0.05)


@pytest.mark.parametrize("mesh, message", [
    ((np.zeros((0, 3)), np.zeros((0, 3), dtype=int)), "empty"),
    ((np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0], [0, 0, 1.0]]), np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3],
                                                                               [1, 2, 3]])), "NaN"),
    # a fin: two triangles on one plane sharing an edge, non-manifold and without volume
    ((np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0.2, 0.2, 0.0]]), np.array([[0, 1, 2], [1, 3, 2]])),
     "degenerate"),
])
def test_bad_meshes_raise_clear_errors(mesh, message):
    with pytest.raises(MeshError, match=message):
        intake(mesh)


def test_a_mesh_in_millimetres_is_refused_naming_the_units():
    box = trimesh.creation.box((300.0, 40.0, 20.0))  # a 0.3 m bar given in mm: 300 "m" > max_extent 1.5 m
    with pytest.raises(MeshError, match="expected in metres"):
        intake(box)
    assert intake(trimesh.creation.box((0.3, 0.04, 0.02))).manifold  # the same bar in metres


def test_a_flat_plate_tilted_across_every_axis_is_degenerate():
    # two triangles on the plane z = x + y: a 0.2 x 0.2 x 0.4 m bounding box, every side above
    # min_extent, but a convex hull of zero volume
    plate = (np.array([[0, 0, 0], [0.2, 0, 0.2], [0, 0.2, 0.2], [0.2, 0.2, 0.4]]), np.array([[0, 1, 2], [1, 3, 2]]))
    with pytest.raises(MeshError, match="degenerate"):
        intake(plate)


def test_an_inside_out_mesh_is_turned_outward():
    box = trimesh.creation.box((0.3, 0.04, 0.02))
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    assert inverted.is_winding_consistent and inverted.volume < 0  # consistent, but every normal points in
    tool = intake(inverted)
    assert "fixed normals" in tool.repairs and tool.mesh.volume == pytest.approx(box.volume)  # 0.3*0.04*0.02 m^3


def test_the_hull_cache_key_changes_with_the_faces_and_every_coacd_parameter_but_not_the_folder(tmp_path):
    box = trimesh.creation.box((0.3, 0.04, 0.02))
    key = mesh_key(box, HullConfig())
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)  # same vertices, other faces
    assert mesh_key(inverted, HullConfig()) != key
    for change in ({"threshold": 0.2}, {"seed": 1}, {"max_hulls": 4}, {"preprocess": "on"}, {"min_hull_volume": 0.0}):
        assert mesh_key(box, HullConfig(**change)) != key, change
    assert mesh_key(box, HullConfig(cache_dir=str(tmp_path))) == key  # where the cache is, not what it holds


def test_non_manifold_mesh_is_rejected_when_strict_and_repaired_otherwise(cfg):
    box = trimesh.creation.box((0.3, 0.04, 0.02))
    two = trimesh.util.concatenate([box, box.copy().apply_translation((0.3, 0.04, 0.0))])  # share an edge
    holed = intake(trimesh.Trimesh(box.vertices, box.faces[:-1]), IntakeConfig(allow_non_manifold=False))
    assert holed.manifold and "filled holes" in holed.repairs
    with pytest.raises(MeshError, match="not watertight"):
        intake(two, IntakeConfig(allow_non_manifold=False))
    remeshed = intake(two)  # default: CoACD's manifold remeshing takes it
    assert not remeshed.manifold
    assert convex_hulls(remeshed, cfg.hulls).volume == pytest.approx(2 * box.volume, rel=0.5)  # voxel-thickened


def test_batch_continues_past_bad_meshes(cfg, tmp_path):
    task = TaskSpec("A", (0.1, 0.25))
    good = tool_mesh(STICK)
    items = [
        BatchItem("empty", task, (np.zeros((0, 3)), np.zeros((0, 3), dtype=int))),
        BatchItem("nan", task, (np.full((4, 3), np.nan), np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]))),
        BatchItem("missing", task, str(tmp_path / "nope.obj")),
        BatchItem("good", task, (np.asarray(good.vertices), np.asarray(good.faces)), pose_at(task, (0.0, 0.2), 0.3)),
    ]
    seen = []
    results = run_batch(items, workers=2, cfg=cfg, progress=lambda r: seen.append(r.key))
    assert [r.key for r in results] == ["empty", "nan", "missing", "good"] and sorted(seen) == sorted(
        r.key for r in results)
    by_key = {r.key: r.verdict for r in results}
    assert by_key["empty"].reason == by_key["nan"].reason == by_key["missing"].reason == "error"
    assert "MeshError" in by_key["nan"].detail and "does not exist" in by_key["missing"].detail
    assert by_key["good"].reason == "success", by_key["good"].detail
    assert SimVerdict.from_dict(json.loads(json.dumps(by_key["good"].to_dict()))) == by_key["good"]


class _Crash:
    """A mesh whose unpickling kills the worker process, as a crash in native code would."""

    def __reduce__(self):
        return os._exit, (1,)


def test_a_worker_crash_marks_only_its_item(cfg, tmp_path):
    task = TaskSpec("A", (0.1, 0.25))
    missing = str(tmp_path / "nope.obj")  # fails fast in the worker, with its own reason
    items = [BatchItem("crash", task, _Crash()), *(BatchItem(f"ok{i}", task, missing) for i in range(4))]
    by_key = {r.key: r.verdict for r in run_batch(items, workers=2, cfg=cfg)}
    assert by_key.pop("crash").detail == "the worker process died (a crash in native code)"
    assert len(by_key) == 4 and all("does not exist" in v.detail for v in by_key.values())


class _LosesOne(Executor):
    """An executor (a distributed one, say) that loses the item keyed ``lost`` and runs the rest here."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        if args[0].key == "lost":
            future.set_exception(TimeoutError("the remote worker stopped answering"))
        else:
            future.set_result(fn(*args, **kwargs))
        return future


def test_an_executor_failure_is_that_items_error(cfg, tmp_path):
    task = TaskSpec("A", (0.1, 0.25))
    items = [BatchItem(key, task, str(tmp_path / "nope.obj")) for key in ("a", "lost", "b")]
    results = run_batch(items, cfg=cfg, executor=_LosesOne())
    assert [r.key for r in results] == ["a", "lost", "b"]
    lost = results[1].verdict
    assert lost.reason == "error" and lost.detail == ("the executor failed on this item: TimeoutError: "
                                                      "the remote worker stopped answering")
    assert all("does not exist" in r.verdict.detail for r in (results[0], results[2]))


def test_cli_writes_verdict_and_video(cfg, tmp_path, capsys):
    mesh_path = tmp_path / "stick.stl"
    tool_mesh(STICK).export(mesh_path)
    task = TaskSpec("A", (0.1, 0.25))
    pose = pose_at(task, (0.0, 0.2), 0.3)
    out, video = tmp_path / "verdict.json", tmp_path / "rollout.mp4"
    code = cli_main(["--mesh", str(mesh_path), "--task", json.dumps(task.to_dict()), "--pose",
                     json.dumps(pose.to_dict()), "--out", str(out), "--video", str(video), "--cache-dir",
                     cfg.hulls.cache_dir])
    verdict = json.loads(out.read_text())
    assert code == 0 and verdict["reason"] == "success", verdict
    assert video.stat().st_size > 10_000
    printed = capsys.readouterr()
    assert json.loads(printed.out) == verdict  # stdout is the verdict's JSON, the summary on stderr
    assert printed.err.strip() == f"robot check: success; rollout video {video}"
    assert cli_main(["--mesh", str(tmp_path / "none.stl"), "--task", json.dumps(task.to_dict())]) == 2
    assert "does not exist" in capsys.readouterr().err
    junk = tmp_path / "junk.obj"
    junk.write_text("not a mesh\n")
    assert cli_main(["--mesh", str(junk), "--task", json.dumps(task.to_dict())]) == 2
    assert f"mesh file '{junk}' holds no triangle faces" in capsys.readouterr().err
    tiny = tmp_path / "tiny.obj"  # a millimetre cube: accepted as a solid, too small for a convex part
    trimesh.creation.box((1e-3, 1e-3, 1e-3)).export(tiny)
    assert cli_main(["--mesh", str(tiny), "--task", json.dumps(task.to_dict()), "--cache-dir", cfg.hulls.cache_dir]) == 2
    err = capsys.readouterr().err
    assert f"error: --mesh {tiny}: CoACD returned" in err and "[0.001, 0.001, 0.001] m across, is too small" in err
    bad = tmp_path / "task.json"  # each refusal names the flag, the file and the field
    for spec, message in (({"scenario": "A", "target": 5}, "TaskSpec.target must be (x, y) [m], got 5"),
                          ({"scenario": "A", "target": [0, 0.3], "obstacles": [{"cx": 0, "cy": 0.1, "hx": -1, "hy": 1}]},
                           "TaskSpec.obstacles[0]: Box.hx must be")):
        bad.write_text(json.dumps(spec))
        assert cli_main(["--mesh", str(mesh_path), "--task", str(bad)]) == 2
        assert f"error: --task {bad}: {message}" in capsys.readouterr().err
    assert cli_main(["--mesh", str(mesh_path), "--task", json.dumps({"scenario": "A", "target": 5})]) == 2
    assert "error: --task inline JSON: TaskSpec.target" in capsys.readouterr().err


def test_crosscheck_confusion_matrix(tmp_path):
    ok, bad = SimVerdict(True, "success"), SimVerdict(False, "boundary", "hand past y_b")
    err = SimVerdict(False, "error")
    rows = [CrossRow("a1", "A", True, ok), CrossRow("a2", "A", True, bad), CrossRow("a3", "A", False, bad),
            CrossRow("b1", "B", False, ok), CrossRow("b2", "B", True, err)]
    summary = write_report(rows, str(tmp_path))
    a, everything = summary["types"]["A"], summary["types"]["all"]
    assert (a["both"], a["only_2d"], a["only_sim"], a["neither"]) == (1, 1, 0, 1)
    assert a["agreement"] == pytest.approx(2 / 3) and everything["errors"] == 1
    assert [d["key"] for d in summary["disagreements"]] == ["a2", "b1"]
    assert "| A | 3 |" in (tmp_path / "crosscheck.md").read_text()
    assert json.loads((tmp_path / "crosscheck.json").read_text())["rows"][0]["sim"]["reason"] == "success"


def test_min_behind_sweep_relabels_pairs_with_the_2d_check_at_each_value():
    from validate.crosscheck import min_behind_sweep

    task = TaskSpec("A", (0.0, 0.35))  # the target 0.35 m behind the line y = 0
    extra = {"task": task.to_dict()}
    long, short = ToolSpec("stick", 0.5, 0.03, 0.02), ToolSpec("stick", 0.4, 0.03, 0.02)
    rows = [CrossRow("long", "A", True, SimVerdict(True, "success"), extra={**extra, "tool": long.to_dict()}),
            CrossRow("short", "A", True, SimVerdict(True, "success"), extra={**extra, "tool": short.to_dict()}),
            CrossRow("error", "A", True, SimVerdict(False, "error"), extra={**extra, "tool": long.to_dict()})]
    # 0.15 / 0.05 m behind the line: both feasible at 0.03 m, only the long one at 0.1, neither at 0.2
    sweep = min_behind_sweep(rows, (0.03, 0.1, 0.2))
    assert [sweep[v]["all"] for v in (0.03, 0.1, 0.2)] == [1.0, 0.5, 0.0] and sweep[0.1]["A"] == 0.5


def test_results_are_written_as_strict_json(tmp_path):
    import json

    from sim.dataset.store import json_safe, write_json
    from validate.report import write_rows_json

    record = {"ik_error": float("nan"), "stats": {"times": (1.5, float("inf"))}, "reason": "no_plan"}
    assert json_safe(record) == {"ik_error": None, "stats": {"times": [1.5, None]}, "reason": "no_plan"}
    write_json(tmp_path / "r.json", record)

    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    assert json.loads((tmp_path / "r.json").read_text(), parse_constant=refuse) == json_safe(record)
    for head in ({}, {"meta": {"n": 2, "rate": float("nan")}}):  # the row reports too, with or without a head
        write_rows_json(str(tmp_path / "rows.json"), head, [record, {"ik_error": 0.001}])
        rows = json.loads((tmp_path / "rows.json").read_text(), parse_constant=refuse)
        assert rows == json_safe(head) | {"rows": [json_safe(record), {"ik_error": 0.001}]}


@pytest.fixture(scope="module")
def press_scene(cfg):
    """(scene, press plan, hover plan) for the stick on task A with a low box far from its path.

    The hover plan is planned as if the tool's underside over the cap were 20 mm lower than it is,
    so the tool stops 13 mm above the cap's top (20 mm less the 7 mm press depth) and never touches it.
    """
    from validate.plan import plan_press

    task = TaskSpec("A", (0.1, 0.25), (Box(-0.35, 0.45, 0.03, 0.03, 0.02),))  # 2 cm tall, 0.4 m from the target
    pose, hulls, _, scene = _grasped_stick(cfg, task, visual=False)
    under = underside_at(hull_planes(hulls.parts), pose.contact, task.target_radius)
    press, hover = plan_press(scene, task, pose, under, cfg.plan), plan_press(scene, task, pose, under - 0.02, cfg.plan)
    assert press.ok and hover.ok, (press.detail, hover.detail)
    return scene, press, hover


def test_a_button_pushed_down_without_the_tool_on_its_cap_is_not_pressed(cfg, press_scene):
    from validate.rollout import rollout

    scene, _, hover = press_scene
    untouched = rollout(scene, hover, cfg.rollout)
    assert untouched.reason == "not-pressed" and untouched.press_depth == 0.0, untouched.detail

    def push(data, reason):  # something other than the tool holds the cap 6 mm down, past the 4 mm threshold
        data.qpos[scene.button_qpos] = -0.006

    pushed = rollout(scene, hover, cfg.rollout, on_step=push)
    assert pushed.press_depth >= cfg.rollout.press_threshold  # the joint did travel far enough ...
    assert pushed.reason == "not-pressed", pushed.detail  # ... but the tool never touched the cap


def test_a_joint_faster_than_max_speed_ends_the_rollout_as_unstable(cfg, press_scene):
    from validate.rollout import rollout

    scene, press, _ = press_scene
    assert rollout(scene, press, cfg.rollout).reason == "success"
    # 1 mrad/s: the arm passes it as soon as it starts tracking the plan, well before the press
    slow = rollout(scene, press, dataclasses.replace(cfg.rollout, max_speed=1e-3))
    assert slow.reason == "unstable" and "diverged" in slow.detail, slow.detail
    assert slow.sim_time < press.times[-1] and slow.press_depth < cfg.rollout.press_threshold


def test_contacts_are_classified_by_the_groups_of_their_geoms(press_scene):
    from validate.rollout import _classify

    scene = press_scene[0]
    one = {name: min(ids) for name, ids in scene.geoms.items()}  # a geom of each group
    expected = {("arm", "table"): "collision", ("arm", "obstacles"): "collision",
                ("tool", "obstacles"): "collision", ("arm", "guard"): "boundary",
                ("tool", "button"): None, ("tool", "table"): None}
    for (a, b), reason in expected.items():
        assert _classify(scene, one[a], one[b]) == reason, (a, b)
        assert _classify(scene, one[b], one[a]) == reason, (b, a)  # the order MuJoCo lists them in is arbitrary


def test_a_verdict_whose_success_contradicts_its_reason_is_refused():
    with pytest.raises(ValueError, match="contradicts"):
        SimVerdict(True, "collision")
    with pytest.raises(ValueError, match="contradicts"):
        SimVerdict(False, "success")


def test_a_null_stat_in_a_verdict_dict_reads_as_not_measured():
    verdict = SimVerdict.from_dict({"success": False, "reason": "unreachable", "stats": {"ik_error": None,
                                                                                          "attempts": 1.0}})
    assert math.isnan(verdict.stats["ik_error"])  # NaN, not 0.0: no IK error was measured
    assert verdict.stats["attempts"] == 1.0


def test_grasp_on_the_preferred_line_is_nearest_the_base():
    import shapely

    from validate.grasp import GraspConfig

    g = GraspConfig()
    plate = shapely.box(-0.2, -0.1, 0.2, 0.1)  # 0.4 m wide, wholly behind the limit's line
    boundary_y = 0.2  # the preferred line lies at y = 0.2 - 0.12 = 0.08, across the plate
    for base_x, want_x in ((0.1, 0.1), (-0.1, -0.1), (0.5, 0.2 - g.inset)):  # clipped to the inset outline
        grasp = choose_grasp(plate, Pose(0.0, 0.0, 0.0), boundary_y, -0.01, (base_x, -0.45), 0.5)
        assert grasp.world_point == pytest.approx((want_x, boundary_y - g.preferred_setback))
        assert grasp.setback == pytest.approx(g.preferred_setback)


def test_the_carry_height_clears_the_tallest_obstacle():
    cfg = PlanConfig()
    task = TaskSpec("C", (0.0, 0.3), (Box.from_bounds(-0.2, 0.2, 0.0, 0.22, 0.05),
                                      Box.from_bounds(0.1, 0.2, 0.3, 0.22, 0.12)))
    _, heights, press = tool_targets(task, pose_at(task, (0.0, 0.2), 0.0), -0.01, cfg)
    assert heights[0] == pytest.approx(0.12 + cfg.carry_clearance)
    assert heights[press] == pytest.approx(BUTTON_HEIGHT - cfg.press_depth)
    assert all(a > b for a, b in itertools.pairwise(heights))  # lowered all the way


def test_segment_times_follow_the_tool_speed_and_the_joint_speed_limit():
    import mink

    from validate.arm import MAX_JOINT_SPEED
    from validate.plan import _timing

    cfg = PlanConfig()
    targets = [mink.SE3.from_translation(np.array([0.0, 0.3, z])) for z in (0.10, 0.07, 0.05, 0.045)]
    qpos = np.zeros((4, 6))
    qpos[1, 0] = 1.0  # segment 1 turns joint 1 by 1 rad, slower than its 3 cm at the descent speed
    qpos[2:, 0] = 1.0
    times = _timing(qpos, targets, 2, cfg)  # waypoints 2 and 3 press
    joint = 1.0 / (cfg.speed_fraction * MAX_JOINT_SPEED[0])
    want = np.cumsum([cfg.settle_time, max(joint, 0.03 / cfg.descent_speed), 0.02 / cfg.press_speed,
                      max(0.005 / cfg.press_speed, 0.05)])
    np.testing.assert_allclose(times, want)


def test_plan_and_ik_configs_refuse_bad_values():
    from validate.errors import ConfigError
    from validate.ik import SEED_TURNS, IKConfig

    with pytest.raises(ConfigError, match="table_clearance"):  # at or above the press height of the underside
        PlanConfig(table_clearance=BUTTON_HEIGHT - PlanConfig().press_depth)
    with pytest.raises(ConfigError, match="IKConfig.seeds"):
        IKConfig(seeds=len(SEED_TURNS) + 1)


def test_ik_reaches_only_within_both_tolerances_and_seeds_as_many_postures_as_asked():
    from types import SimpleNamespace

    from validate.ik import SEED_TURNS, IKConfig

    ik = SimpleNamespace(cfg=IKConfig())
    assert ToolIK.reached(ik, 0.004, 0.01)
    assert not ToolIK.reached(ik, 0.006, 0.01) and not ToolIK.reached(ik, 0.004, 0.03)
    arm = np.arange(6)
    ik = SimpleNamespace(cfg=IKConfig(seeds=len(SEED_TURNS)), home=np.zeros(8), scene=SimpleNamespace(arm_qpos=arm))
    seeds = ToolIK.seeds(ik)
    assert len(seeds) == len(SEED_TURNS)
    assert [(q[0], q[5]) for q in seeds] == [tuple(t) for t in SEED_TURNS]  # home is 0 here: the turns themselves


def test_ranked_poses_never_repeat_a_pose_even_at_zero_spacing():
    from models.tools import footprint
    from validate.poses import ranked_poses

    task = TaskSpec("C", (0.0, 0.3), (Box(0.0, 0.22, 0.12, 0.02),))
    poses = ranked_poses(task, footprint(HOOK), 0.06, 6, min_spacing=0.0)
    assert len(poses) == 6 and len(set(poses)) == 6  # the two rankings often agree on the best pose


def test_footprint_joins_hairline_gaps_and_keeps_the_largest_separate_piece():
    handle = trimesh.creation.box((0.03, 0.3, 0.02)).vertices  # x in [-0.015, 0.015], y in [-0.15, 0.15]
    bar = trimesh.creation.box((0.1, 0.03, 0.02)).vertices + [0.0655, 0.135, 0.0]  # 0.5 mm right of the handle
    stray = trimesh.creation.box((0.02, 0.02, 0.02)).vertices + [0.3, 0.0, 0.0]  # a separate speck
    shape = footprint_of_hulls((handle, bar, stray))
    assert shape.geom_type == "Polygon"
    assert shape.area == pytest.approx(0.03 * 0.3 + 0.1 * 0.03 + 0.0005 * 0.03, rel=1e-3)  # the gap filled, no speck
    assert shape.bounds == pytest.approx((-0.015, -0.15, 0.1155, 0.15))


def test_ranked_poses_leave_the_tool_clear_of_the_obstacle_with_room_for_the_hand():
    import shapely
    from shapely import affinity

    from models.tools import footprint
    from validate.poses import ranked_poses

    task = TaskSpec("C", (0.0, 0.3), (Box(0.0, 0.22, 0.12, 0.02),))
    fp, need = footprint(HOOK), 0.06
    wall = shapely.box(*task.obstacles[0].bounds)
    for pose in ranked_poses(task, fp, need, 3):
        placed = affinity.translate(affinity.rotate(fp, pose.theta, origin=(0.0, 0.0), use_radians=True),
                                    pose.x, pose.y)
        assert placed.intersection(wall).area == 0.0
        assert task.boundary_y - placed.bounds[1] >= need - 1e-9  # rule 2 before rule 3's "most behind"


def test_an_ik_iteration_moves_no_joint_further_than_max_step(cfg):
    from validate.ik import AVOID, IKConfig

    task = TaskSpec("A", (0.1, 0.3))
    pose, _, z_min, scene = _grasped_stick(cfg, task)
    target = tool_targets(task, pose, z_min, PlanConfig())[0][0]
    free = ToolIK(scene)
    q_free, *_ = free.solve(target, free.home, AVOID, 1)  # one iteration: a single step from home
    ik = ToolIK(scene, IKConfig(max_step=0.02))
    q, *_ = ik.solve(target, ik.home, AVOID, 1)
    moved = np.abs(q - ik.home)[scene.arm_qpos]
    assert np.abs(q_free - free.home)[scene.arm_qpos].max() > 0.02  # the step it would take is larger
    assert moved.max() == pytest.approx(0.02)  # scaled down to the limit
