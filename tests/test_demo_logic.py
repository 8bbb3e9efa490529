"""The cheap logic of ``toolsynth demo`` and ``toolsynth imagine``: flags refused before any work,
the terminal summary read from a report's content."""

import json
from types import SimpleNamespace

import pytest

from models.cameras import N_TOOL_VIEWS
from sim.errors import SpecError
from sim.specs import Box, TaskSpec, ToolSpec
from toolsynth.demo import DEMO_TOOLS, DemoConfig, demo_tasks, summary_text, warm_starts
from toolsynth.imagine import ImagineArgs, check_out_folder

TASK = json.dumps(TaskSpec("A", (0.0, 0.3)).to_dict())
TOOL = json.dumps(ToolSpec("stick", 0.3, 0.03, 0.02).to_dict())


def test_a_demo_may_skip_imagination_with_zero_steps_but_not_take_negative_ones(tmp_path):
    assert DemoConfig(out=tmp_path, max_steps=0).max_steps == 0  # 0 is a budget: the warm start as it is
    with pytest.raises(SpecError, match="--max-steps must be >= 0, got -1"):
        DemoConfig(out=tmp_path, max_steps=-1)


def test_imagine_accepts_every_tool_view_and_refuses_the_one_past_the_last(tmp_path):
    for view in (0, N_TOOL_VIEWS - 1):  # views are numbered 0 .. N - 1
        assert ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=TASK, tool=TOOL, view=view).view_index == view
    for view in (-1, N_TOOL_VIEWS):  # index N is the store's top-down view, not one ψ reads
        with pytest.raises(SpecError, match=r"--view must be in \[0, "):
            ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=TASK, tool=TOOL, view=view)


def test_imagine_refuses_a_view_number_for_a_tool_given_as_its_view(tmp_path):
    images = {"tool_image": tmp_path / "v.png", "tool_silhouette": tmp_path / "m.png"}
    assert ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=TASK, **images).view_index == 0
    with pytest.raises(SpecError, match="--tool-image is the view itself"):
        ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=TASK, view=3, **images)


@pytest.mark.parametrize("box", [(0.2, 0.2, 0.5, 0.25), (-0.1, -0.05, 0.1, 0.02), (-0.1, 0.55, 0.1, 0.62)])
def test_imagine_refuses_a_task_obstacle_outside_the_workspace(tmp_path, box):
    edge = TaskSpec("B", (0.0, 0.3), (Box.from_bounds(-0.45, 0.1, 0.45, 0.15), Box.from_bounds(-0.1, 0.5, 0.1, 0.6)))
    assert ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=json.dumps(edge.to_dict()), tool=TOOL).task_spec
    task = json.dumps(TaskSpec("B", (0.0, 0.3), (Box.from_bounds(*box),)).to_dict())  # past x = 0.45, y = 0 or 0.6
    with pytest.raises(SpecError, match=r"--task inline JSON: obstacles\[0\] spans .* must lie in the workspace"):
        ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=task, tool=TOOL)


def test_imagine_keeps_a_users_files_of_the_names_it_writes(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "tool.json").write_text(TOOL)  # written by hand, not by a run
    (out / "pose.json").write_text("{}")
    with pytest.raises(SpecError, match=r"holds tool.json, pose.json but no verdict.json"):
        check_out_folder(ImagineArgs(checkpoint=tmp_path / "c.pt", out=out, task=TASK, tool=TOOL))
    (out / "pose.json").unlink()
    # given as --tool, it is read before the run writes it back: nothing is lost
    check_out_folder(ImagineArgs(checkpoint=tmp_path / "c.pt", out=out, task=TASK, tool=str(out / "tool.json")))
    (out / "pose.json").write_text("{}")
    (out / "verdict.json").write_text("{}")  # an earlier run's folder: its files are the run's to replace
    check_out_folder(ImagineArgs(checkpoint=tmp_path / "c.pt", out=out, task=TASK, tool=TOOL))
    check_out_folder(ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path / "new", task=TASK, tool=TOOL))


@pytest.mark.parametrize("index, slot", [(1, 0), (0, 1), (2, 2)])
def test_imagine_refuses_index_or_slot_without_data(tmp_path, index, slot):
    # either one alone picks from --data, so either one without --data is a mistake
    with pytest.raises(SpecError, match="--index and --slot pick a task and tool of --data"):
        ImagineArgs(checkpoint=tmp_path / "c.pt", out=tmp_path, task=TASK, tool=TOOL, index=index, slot=slot)


def test_summary_says_pressed_for_a_success_and_the_reason_for_a_failure():
    task = {"scenario": "A"}
    report = {"tasks": [task, {"scenario": "B"}], "imagined": [],
              "sim": [{"scenario": "A", "tool": "stick", "success": True, "reason": "success"},
                      {"scenario": "A", "tool": "imagined-A", "success": False, "reason": "collision"}]}
    lines = summary_text(report).splitlines()
    row_a = next(line for line in lines if line.startswith("A "))
    assert "stick: pressed" in row_a and "imagined: collision" in row_a
    assert "pressed" not in row_a.split("imagined:")[1]
    assert next(line for line in lines if line.startswith("B ")).endswith("not tried")
    assert lines[-1] == "robot check: 1 of 2 tools pressed the button"  # one success among the two rows


def test_imagination_starts_from_each_tasks_first_infeasible_toolkit_tool():
    from models.tools import footprint
    from sim.feasibility import check

    tasks = demo_tasks(0)
    verdicts = [[check(t, footprint(tool)) for _, tool in DEMO_TOOLS] for t in tasks]
    starts = warm_starts(verdicts)
    assert len(starts) == len(tasks)
    for vs, c in zip(verdicts, starts):
        assert not vs[c].feasible and all(v.feasible for v in vs[:c])
    as_verdicts = [[SimpleNamespace(feasible=bool(f)) for f in row] for row in ([1, 0, 0], [0, 1], [1, 1, 0])]
    assert warm_starts(as_verdicts) == [1, 0, 2]  # the first, in toolkit order, that fails


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # imageio's legacy plugins, tried in turn
def test_a_file_that_is_no_image_is_refused_without_plugin_advice(tmp_path):
    from toolsynth.imagine import read_image

    fake = tmp_path / "task.png"
    fake.write_text("not an image\n")
    with pytest.raises(SpecError, match=rf"--task-image {fake}: cannot read it as an image") as exc:
        read_image(fake, "--task-image")
    assert "pip install" not in str(exc.value) and "\n" not in str(exc.value)
