"""Specs validate their fields and round-trip through JSON."""

import json
import re

import numpy as np
import pytest

from sim.errors import SpecError
from sim.scenarios import sample_task, sample_tool
from sim.specs import SCENARIO_TYPES, Box, Pose, TaskSpec, ToolSpec, Verdict, dumps


@pytest.mark.parametrize("kwargs,field", [
    ({"kind": "spoon"}, "kind"),
    ({"handle_length": -0.1}, "handle_length"),
    ({"handle_length": 2.0}, "handle_length"),
    ({"handle_width": 0.0}, "handle_width"),
    ({"thickness": float("nan")}, "thickness"),
    ({"hook_side": "up"}, "hook_side"),
    ({"texture": 99}, "texture"),
    ({"texture": True}, "texture"),  # JSON's true is no texture index
    ({"handle_length": True}, "handle_length must be a finite positive length"),  # nor a length
])
def test_bad_tool_fields_name_the_field(kwargs, field):
    base = {"kind": "hook", "handle_length": 0.4, "handle_width": 0.03, "thickness": 0.02, "hook_length": 0.1}
    with pytest.raises(SpecError, match=field):
        ToolSpec(**{**base, **kwargs})


def test_stick_with_a_hook_length_is_rejected():
    with pytest.raises(SpecError, match="hook_length"):
        ToolSpec("stick", 0.4, 0.03, 0.02, hook_length=0.1)


def test_a_tool_must_fit_its_views():
    from models.cameras import TOOL_VIEW_EXTENT
    from models.tools import footprint
    from sim.scenarios import TOOL_RANGES

    widest = ToolSpec("hook", *(TOOL_RANGES[k][1] for k in ("handle_length", "handle_width", "thickness", "hook_length")))
    x0, y0, x1, y1 = footprint(widest).bounds  # the sampler's largest tool, centred, within the frame
    assert max(abs(v) for v in (x0, y0, x1, y1)) < TOOL_VIEW_EXTENT / 2 and np.hypot(x1 - x0, y1 - y0) < TOOL_VIEW_EXTENT
    with pytest.raises(SpecError, match=r"footprint is 0\.76[0-9] m across its diagonal.*frame 0\.75 m"):
        ToolSpec("hook", 0.7, 0.05, 0.02, 0.26)  # each dimension allowed, together too large to be seen whole


def test_bad_task_fields():
    with pytest.raises(SpecError, match="scenario"):
        TaskSpec("Z", (0.0, 0.3))
    with pytest.raises(SpecError, match="beyond the boundary"):
        TaskSpec("A", (0.0, -0.1))
    for target in ((0.44, 0.3), (-2.0, 0.3), (0.0, 0.61)):  # the button past a side line, or too far out
        with pytest.raises(SpecError, match=r"must lie in the workspace: the button \(radius 0.015\) between"):
            TaskSpec("A", target)
    TaskSpec("A", (-0.435, 0.6))  # the button's edge on a side line, its centre at the lines' far end
    with pytest.raises(SpecError, match="hx"):
        Box(0.0, 0.2, -0.1, 0.1)


def test_unknown_scenario_type_lists_the_valid_ones():
    with pytest.raises(SpecError, match=re.escape(f"valid types are {list(SCENARIO_TYPES)}")):
        sample_task("Z", np.random.default_rng(0))


def test_unknown_field_in_json():
    with pytest.raises(SpecError, match="unknown field"):
        ToolSpec.from_dict({"kind": "stick", "handle_length": 0.3, "handle_width": 0.02, "thickness": 0.02,
                            "colour": "red"})
    with pytest.raises(SpecError, match=r"missing field\(s\) \['target'\]"):
        TaskSpec.from_dict({"scenario": "A"})
    with pytest.raises(SpecError, match=r"missing field\(s\) \['scenario'\]"):
        TaskSpec.from_dict({"target": [0.0, 0.3]})


@pytest.mark.parametrize(("read", "value", "said"), [
    (TaskSpec.from_dict, [1, 2], "TaskSpec: expected a JSON object of its fields"),
    (ToolSpec.from_dict, "hook", "ToolSpec: expected a JSON object of its fields"),
    (Pose.from_dict, 3.0, "Pose: expected a JSON object of its fields"),
    (TaskSpec.from_dict, {"scenario": "A", "target": [0, 0.3], "obstacles": [5]}, "Box: expected a JSON object"),
    (TaskSpec.from_dict, {"scenario": "A", "target": [0, 0.3], "obstacles": 5}, "obstacles must be a list of boxes"),
])
def test_json_that_is_not_an_object_of_fields_is_named(read, value, said):
    with pytest.raises(SpecError, match=said):
        read(value)


def test_round_trip():
    rng = np.random.default_rng(3)
    for s in "ABCDE":
        t = sample_task(s, rng)
        assert TaskSpec.from_dict(json.loads(dumps(t))) == t
    tool = sample_tool(rng)
    assert ToolSpec.from_dict(json.loads(dumps(tool))) == tool
    v = Verdict(True, "feasible", Pose(0.1, 0.2, 0.3, (0.0, 0.1)), {"poses": 3.0})
    assert Verdict.from_dict(json.loads(dumps(v))) == v


def test_a_bad_pose_names_its_field():
    good = {"x": 0.1, "y": -0.2, "theta": 0.3, "contact": [0.0, 0.25]}
    assert Pose.from_dict(good) == Pose(0.1, -0.2, 0.3, (0.0, 0.25)) and Pose.from_dict(good).contact == (0.0, 0.25)
    for change, said in (({"x": "left"}, "Pose.x must be a finite number, got 'left'"),
                         ({"theta": float("nan")}, "Pose.theta must be a finite number"),
                         ({"contact": [1.0, 2.0, 3.0]}, "Pose.contact must be two numbers"),
                         ({"contact": 3}, "Pose.contact must be two numbers"),
                         ({"contact": [0.0, float("inf")]}, "Pose.contact must be a finite number")):
        with pytest.raises(SpecError, match=re.escape(said)):
            Pose.from_dict({**good, **change})


def test_samplers_stay_in_the_workspace():
    rng = np.random.default_rng(0)
    for s in "ABCDE":
        for _ in range(50):
            t = sample_task(s, rng)
            assert t.scenario == s
            assert -0.45 < t.target[0] < 0.45 and 0.0 < t.target[1] < 0.6
            for b in t.obstacles:
                x0, y0, x1, y1 = b.bounds
                assert -0.45 - 1e-9 <= x0 < x1 <= 0.45 + 1e-9 and 0.0 < y0 < y1 < 0.6
                # no obstacle covers the target
                assert not (x0 <= t.target[0] <= x1 and y0 <= t.target[1] <= y1)


def _gap(t):
    left, right = sorted(t.obstacles, key=lambda b: b.bounds[0])
    return left.bounds[2], right.bounds[0]


def test_b_targets_lie_behind_the_gap_and_behind_the_solid_band():
    """B's target must sometimes sit behind the band, not the gap, or its place never matters."""
    from sim.scenarios import B_TARGET_SPREAD

    rng = np.random.default_rng(1)
    behind_band = 0
    for _ in range(400):
        t = sample_task("B", rng)
        gap_lo, gap_hi = _gap(t)
        assert abs(t.target[0] - (gap_lo + gap_hi) / 2) <= B_TARGET_SPREAD + 1e-4
        assert t.target[1] > t.obstacles[0].bounds[3]  # behind the band
        behind_band += not gap_lo <= t.target[0] <= gap_hi
    assert 0.3 < behind_band / 400 < 0.9


def test_sampler_version_1_keeps_b_targets_behind_the_gap_and_other_types_unchanged():
    for i in range(100):
        t = sample_task("B", np.random.default_rng(i), version=1)
        gap_lo, gap_hi = _gap(t)
        assert abs(t.target[0] - (gap_lo + gap_hi) / 2) <= (gap_hi - gap_lo) / 4 + 1e-4
        for s in "ACDE":
            assert sample_task(s, np.random.default_rng(i), version=1) == sample_task(s, np.random.default_rng(i))
    with pytest.raises(SpecError, match="sampler version 7.*valid versions are \\[1, 2\\]"):
        sample_task("B", np.random.default_rng(0), version=7)


def test_a_mirrored_hook_is_the_mirror_image_of_its_footprint():
    import shapely.affinity

    from models.tools import footprint

    hook, stick = ToolSpec("hook", 0.4, 0.03, 0.02, 0.12, "left"), ToolSpec("stick", 0.4, 0.03, 0.02)
    assert hook.mirrored().hook_side == "right" and hook.mirrored().mirrored() == hook and stick.mirrored() == stick
    flipped = shapely.affinity.scale(footprint(hook), -1, 1, origin=(0, 0))
    assert footprint(hook.mirrored()).symmetric_difference(flipped).area < 1e-12
    task = TaskSpec("B", (0.1, 0.3), (Box.from_bounds(-0.45, 0.15, 0.05, 0.2),))
    assert task.mirrored().target == (-0.1, 0.3)
    assert task.mirrored().obstacles[0].bounds == pytest.approx((-0.05, 0.15, 0.45, 0.2))


def test_d_walls_are_closed_on_either_side_about_equally_often():
    rng = np.random.default_rng(0)
    sides = []
    for _ in range(100):
        (wall,) = sample_task("D", rng).obstacles
        x0, _, x1, _ = wall.bounds
        left, right = abs(x0 + 0.45) < 1e-9, abs(x1 - 0.45) < 1e-9
        assert left != right  # reaches exactly one side line
        sides.append("left" if left else "right")
    # closed side left or right with probability 1/2: 100 draws give 50 ± 5 of each (one sd)
    assert sides.count("left") >= 30 and sides.count("right") >= 30


def test_no_stick_passes_a_sampled_c_or_d_wall_within_60_degrees():
    """The module docstring's claim: the wall reaches >= 0.18 m to the side of the target, which a
    stick can not get round over at most (0.035 + 0.04) m tan 60° ≈ 0.13 m; the wall spans 0.36-0.44 m."""
    import math

    reach = (0.035 + 0.04) * math.tan(math.radians(60))  # target at most 3.5 cm behind a wall at most 4 cm deep
    rng = np.random.default_rng(1)
    for _ in range(100):
        c = sample_task("C", rng)
        (wall,) = c.obstacles
        x0, _, x1, _ = wall.bounds
        assert 0.36 - 1e-4 <= x1 - x0 <= 0.44 + 1e-4  # coordinates are rounded to 0.1 mm
        assert min(c.target[0] - x0, x1 - c.target[0]) >= 0.18 - 1e-4 > reach
        d = sample_task("D", rng)
        (wall,) = d.obstacles
        x0, _, x1, _ = wall.bounds
        open_end = x1 if abs(x0 + 0.45) < 1e-9 else x0
        assert abs(open_end - d.target[0]) >= 0.18 - 1e-4 > reach
