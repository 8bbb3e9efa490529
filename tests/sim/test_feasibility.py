"""The 2D check on hand-built cases whose answer follows from geometry."""

import math

import numpy as np
import pytest
import shapely

from models.tools import footprint
from sim.errors import SpecError
from sim.feasibility import (
    REASON_COLLIDES,
    REASON_NOT_BEHIND,
    CheckConfig,
    check,
    contact_points,
    place,
    pose_violations,
)
from sim.specs import Box, Pose, TaskSpec, ToolSpec

W = 0.45  # workspace half width


def stick(length, width=0.03):
    return footprint(ToolSpec("stick", length, width, 0.02))


def hook(side, hook_length=0.24, length=0.55, width=0.025):
    return footprint(ToolSpec("hook", length, width, 0.02, hook_length, side))


def test_stick_length_for_a_task():
    # The tip touches the target 1 mm inside the polygon; 6.5 cm must lie behind y_b = 0:
    # a stick reaching a target at y = 0.30 needs L >= 0.30 + 0.065 + 0.001.
    task = TaskSpec("A", (0.0, 0.30))
    short = check(task, stick(0.36))
    assert not short.feasible and short.reason == REASON_NOT_BEHIND
    long_ = check(task, stick(0.37))
    assert long_.feasible
    assert pose_violations(task, stick(0.37), long_.pose) == []
    # The proving pose keeps as much of the tool behind the line as it can (up to 4 cm extra).
    longer = check(task, stick(0.5))
    placed = place(stick(0.5), longer.pose)
    assert placed.bounds[1] <= -0.065 - 0.04 + 1e-6


def gap_task(gap, x=0.0):
    band = (0.15, 0.22)
    return TaskSpec("B", (x, 0.30), (Box.from_bounds(-W, band[0], x - gap / 2, band[1]),
                                     Box.from_bounds(x + gap / 2, band[0], W, band[1])))


def test_width_for_a_b_gap():
    task = gap_task(0.05)
    assert not check(task, stick(0.5, width=0.07)).feasible
    assert check(task, stick(0.5, width=0.03)).feasible


def test_tool_one_mm_too_wide_for_the_gap_fails():
    # Gap 2 mm narrower than the stick: any pose through it is 1 mm into both obstacles.
    w = 0.04
    v = check(gap_task(w - 0.002), stick(0.5, width=w))
    assert not v.feasible and v.reason == REASON_COLLIDES


def test_a_grown_task_asks_for_room_beside_its_obstacles():
    # a 3 cm stick through a 4 cm gap has 5 mm each side: it passes with the obstacles grown by
    # 4 mm, not by 6 mm (the gap then 2.8 cm)
    task = gap_task(0.04)
    assert check(task.grown(0.004), stick(0.5, width=0.03)).feasible
    assert check(task.grown(0.006), stick(0.5, width=0.03)).reason == REASON_COLLIDES
    grown = task.grown(0.006)
    for g, b in zip(grown.obstacles, task.obstacles, strict=True):
        assert g.bounds == pytest.approx(np.add(b.bounds, [-0.006, -0.006, 0.006, 0.006]))
    assert grown.target == task.target and task.grown(0.0) == task
    with pytest.raises(SpecError, match="margin must be >= 0"):
        task.grown(-0.001)


def test_tool_one_mm_into_an_obstacle_pose():
    task = TaskSpec("A", (0.0, 0.30), (Box.from_bounds(0.02, 0.1, 0.2, 0.2),))
    poly = stick(0.5, width=0.04)  # x in [-0.02, 0.02] in the tool frame
    inside = Pose(0.001, 0.05, 0.0)  # right edge at x = 0.021: 1 mm into the box
    clear = Pose(-0.001, 0.05, 0.0)
    assert "overlaps obstacle 0" in pose_violations(task, poly, inside)
    assert pose_violations(task, poly, clear) == []


def wall_task(scenario="C", closed=None, tx=0.0, ty=0.40, half=0.20):
    y1 = ty - 0.03
    x0, x1 = tx - half, tx + half
    if closed == "left":
        x0 = -W
    elif closed == "right":
        x1 = W
    return TaskSpec(scenario, (tx, ty), (Box.from_bounds(x0, y1 - 0.03, x1, y1),))


def test_stick_fails_c_and_hook_passes():
    task = wall_task()
    assert not check(task, stick(0.6, width=0.02)).feasible
    v = check(task, hook("left"))
    assert v.feasible
    assert pose_violations(task, hook("left"), v.pose) == []


def test_hook_side_must_match_the_open_side_in_d():
    # Left end closed: the handle must pass right of the wall, the hook reaching back left.
    task = wall_task("D", closed="left")
    assert check(task, hook("left")).feasible
    assert not check(task, hook("right")).feasible
    mirrored = wall_task("D", closed="right")
    assert check(mirrored, hook("right")).feasible
    assert not check(mirrored, hook("left")).feasible


def test_tool_that_cannot_reach_behind_the_boundary_fails():
    v = check(TaskSpec("A", (0.0, 0.50)), stick(0.40))
    assert not v.feasible and v.reason == REASON_NOT_BEHIND and v.pose is None


def test_pose_needing_70_degrees_fails():
    # A block under the target; a stick clears it only when tilted so that its offset at the
    # block's top (2 cm below the target) exceeds 5 cm + half width: tan(theta) > 2.75, theta > 70°.
    # At 75° a 0.65 m stick still reaches 0.65 cos 75° - 0.1 = 6.8 cm behind the line.
    task = TaskSpec("A", (0.0, 0.10), (Box.from_bounds(-0.05, -0.2, 0.05, 0.08),))
    tool = stick(0.65, width=0.01)
    assert not check(task, tool).feasible
    wide_range = check(task, tool, CheckConfig(max_angle=math.radians(80), n_angles=81))
    assert wide_range.feasible
    assert abs(wide_range.pose.theta) > math.radians(70)


def test_contact_points_are_interior_and_deterministic():
    poly = hook("right")
    pts = contact_points(poly, 100)
    assert len(pts) == 100
    assert shapely.contains_xy(poly, pts[:, 0], pts[:, 1]).all()
    assert (contact_points(poly, 100) == pts).all()


def test_proving_pose_puts_the_contact_point_on_the_target():
    task = wall_task()
    poly = hook("left")
    v = check(task, poly)
    placed_contact = place(shapely.Point(v.pose.contact), v.pose)
    assert placed_contact.distance(shapely.Point(task.target)) < 1e-9
    assert abs(v.pose.theta) <= math.radians(60) + 1e-9


def test_empty_polygon_is_infeasible():
    assert not check(TaskSpec("A", (0.0, 0.3)), shapely.Polygon()).feasible


@pytest.mark.parametrize("field,value", [("n_points", 0), ("max_angle", -1.0), ("min_behind", -0.1)])
def test_bad_config(field, value):
    with pytest.raises(ValueError, match=field):
        CheckConfig(**{field: value})


def test_every_proving_pose_holds_and_its_mirror_image_holds_in_the_mirrored_world():
    """A proving pose satisfies every constraint; mirrored about x = 0 with the task and the tool,
    it still does (the geometry is symmetric; the check's finite search need not be,
    ``benchmarks/mirror_check_probe.py``)."""
    import numpy as np
    import shapely.affinity

    from sim.scenarios import sample_task, sample_tool

    rng = np.random.default_rng(5)
    feasible = 0
    for k in range(120):
        task, tool = sample_task("ABCDE"[k % 5], rng), sample_tool(rng)
        poly = footprint(tool)
        v = check(task, poly)
        if not v.feasible:
            continue
        feasible += 1
        assert pose_violations(task, poly, v.pose) == [], (task, tool)
        mirrored = task.mirrored()
        pose = Pose(-v.pose.x, v.pose.y, -v.pose.theta, (-v.pose.contact[0], v.pose.contact[1]))
        assert pose_violations(mirrored, shapely.affinity.scale(poly, -1, 1, origin=(0, 0)), pose) == []
        assert place(shapely.affinity.scale(poly, -1, 1, origin=(0, 0)), pose).equals_exact(
            shapely.affinity.scale(place(poly, v.pose), -1, 1, origin=(0, 0)), 1e-9)
    assert feasible >= 20


def test_no_stick_solves_a_task_of_the_hook_only_types():
    """``sim.scenarios.HOOK_ONLY``, which dataset builds rely on: sticks from the corners of the
    sampler's ranges (short, long, thin, wide) fail every sampled C, D and E task, and a long hook
    solves some of them, so the check is not failing everything."""
    import numpy as np

    from sim.scenarios import HOOK_ONLY, TOOL_RANGES, sample_task

    (l0, l1), (w0, w1) = TOOL_RANGES["handle_length"], TOOL_RANGES["handle_width"]
    sticks = [footprint(ToolSpec("stick", length, width, 0.02)) for length in (l0, l1) for width in (w0, w1)]
    hooks = [footprint(ToolSpec("hook", 0.45, 0.02, 0.02, TOOL_RANGES["hook_length"][1], side))
             for side in ("left", "right")]
    solved = 0
    for scenario in sorted(HOOK_ONLY):
        rng = np.random.default_rng(11)
        for _ in range(20):
            task = sample_task(scenario, rng)
            assert not any(check(task, fp).feasible for fp in sticks), task
            solved += any(check(task, fp).feasible for fp in hooks)
    assert solved >= 25  # of 60


def test_the_pose_search_prefers_the_smallest_rotation():
    # A 0.5 m stick upright on a target at y = 0.30 lies 0.5 - 0.30 - 0.001 - 0.065 = 13.4 cm past the
    # 6.5 cm it needs behind the line, beyond the 4 cm cap: many poses score the same, and the tie
    # goes to the most upright one, not to the most negative angle.
    v = check(TaskSpec("A", (0.0, 0.30)), stick(0.5))
    assert v.feasible and v.pose.theta == 0.0


def test_a_pose_rotated_past_the_limit_is_reported():
    task = TaskSpec("A", (0.0, 0.30))
    pose = Pose(0.0, -0.1, math.radians(70))  # reaches behind the line and touches nothing: only the angle is wrong
    assert pose_violations(task, stick(0.5), pose) == ["rotation 70.0° beyond ±60°"]
    assert pose_violations(task, stick(0.5), Pose(0.0, -0.1, math.radians(-70))) == ["rotation -70.0° beyond ±60°"]


def test_a_proving_pose_holds_when_placed_by_an_independent_rotation():
    """The documented convention, world = R(θ) q + (x, y) with R(θ) the anticlockwise rotation,
    rebuilt with shapely.affinity rather than the module's own ``place``."""
    import shapely.affinity

    # A block below and left of the target, its right edge 1 cm right of it and its top 2 cm below:
    # a stick clears it only coming from the lower right, tilted anticlockwise (θ > 0); even an edge
    # through the target passes the block's corner only once tilted by atan(0.01 / 0.02) ≈ 26.6°.
    task = TaskSpec("A", (0.05, 0.30), (Box.from_bounds(-0.25, 0.0, 0.06, 0.28),))
    tool = stick(0.6, width=0.01)
    v = check(task, tool)
    assert v.feasible and v.pose.theta > math.atan(0.01 / 0.02)

    def placed(geom):
        turned = shapely.affinity.rotate(geom, v.pose.theta, origin=(0, 0), use_radians=True)
        return shapely.affinity.translate(turned, v.pose.x, v.pose.y)

    assert placed(shapely.Point(v.pose.contact)).distance(shapely.Point(task.target)) < 1e-9
    world = placed(tool)
    assert not world.intersects(shapely.box(*task.obstacles[0].bounds))
    assert world.bounds[1] <= task.boundary_y - 0.065 + 1e-9


def test_contact_points_fill_a_thin_hook_with_a_refined_grid():
    # A 1.5 cm wide hook: the first grid, spaced sqrt(area / 94), leaves most of its points outside
    # the thin outline; the grid is refined until all 100 - 6 vertices = 94 grid points fit.
    poly = footprint(ToolSpec("hook", 0.6, 0.015, 0.02, 0.26, "left"))
    pts = contact_points(poly, 100)
    assert len(pts) == 100
    assert shapely.contains_xy(poly, pts[:, 0], pts[:, 1]).all()
