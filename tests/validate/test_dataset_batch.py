"""Batch validation over a (tiny, freshly built) dataset split, the CLI's two forms, the demo hook."""

from __future__ import annotations

import argparse
import json

import pytest

from models.tools import footprint, tool_mesh
from sim.specs import Box, Pose, TaskSpec, ToolSpec
from validate import CrossRow, SimVerdict, ValidateConfig, build_parser, cli_main, cli_run, demo_validate, select_pairs
from validate.crosscheck import load_report
from validate.crossrun import DatasetRun, _save_cases
from validate.dataset import open_split, pair_at, parse_task_ref, quotas, split_dir
from validate.errors import ConfigError
from validate.grasp import GraspConfig, choose_grasp
from validate.hulls import HullConfig


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    from sim.dataset.build import BuildConfig, build

    root = tmp_path_factory.mktemp("data")
    build(BuildConfig("val", root, n=10, library=40, shard_size=5, tool_shard_size=20), progress=False)
    return root


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("coacd"))


def test_selection_is_balanced_deterministic_and_reports_shortfall(split):
    reader = open_split(split_dir(split, "val"))
    pairs, short = select_pairs(reader, 10)
    assert not short and len(pairs) == 10
    cells = [(p.scenario, p.feasible_2d) for p in pairs]
    assert sorted(cells) == sorted((t, lab) for t in "ABCDE" for lab in (True, False))
    assert all((p.pose is not None) == p.feasible_2d for p in pairs)
    again, _ = select_pairs(open_split(split / "val"), 10)
    assert [p.key for p in again] == [p.key for p in pairs]
    few, short = select_pairs(reader, 8, "AB")  # 2 per cell wanted, the split has 1
    assert len(few) == 4 and short == {"A/feasible": 1, "A/infeasible": 1, "B/feasible": 1, "B/infeasible": 1}
    assert quotas(11, "AB") == {("A", True): 3, ("A", False): 3, ("B", True): 3, ("B", False): 2}
    for types in ("AX", "AA", ""):  # a letter of no type, a type twice (its quota would halve), none
        with pytest.raises(ConfigError, match="--types must be distinct letters of ABCDE"):
            select_pairs(reader, 4, types)
    with pytest.raises(ConfigError, match="finished splits under"):
        split_dir(split, "train")


def test_batch_cli_writes_report_examples_and_agrees(split, cache, tmp_path):
    out = tmp_path / "report"
    code = cli_main(["--data", str(split), "--split", "val", "--n", "4", "--types", "AC", "--workers", "1",
                     "--out", str(out), "--examples", "1", "--cache-dir", cache, "--quiet"])
    assert code == 0
    report = json.loads((out / "crosscheck.json").read_text())
    assert report["types"]["all"]["pairs"] == 4 and report["meta"]["pairs"] == 4
    assert report["types"]["all"]["agreement"] == 1.0, report["disagreements"]
    assert set(report["types"]) == {"A", "C", "all"}
    assert "| **all** | 4 |" in (out / "crosscheck.md").read_text()
    rows, meta = load_report(str(out))
    assert len(rows) == 4 and meta["split_dir"].endswith("val") and all("tool" in r.extra for r in rows)
    examples = list((out / "examples").glob("*.mp4"))
    assert len(examples) == 1 and examples[0].with_name(examples[0].stem + "_last.png").is_file()


def test_disagreement_case_is_saved_with_specs_and_video(split, cache, tmp_path):
    reader = open_split(split / "val")
    pair = next(pair_at(reader, i) for i in range(len(reader)) if bool(reader.labels[i][0]))
    fake = CrossRow(pair.key, pair.scenario, True, SimVerdict(False, "collision", "made up"), pair.tool.kind)
    run = DatasetRun(str(split), "val", out=str(tmp_path), videos_per_category=1)
    rows = _save_cases([fake], {pair.key: pair}, ValidateConfig(hulls=HullConfig(cache_dir=cache)), str(tmp_path), run)
    case = tmp_path / "disagreements" / pair.key
    assert json.loads((case / "tool.json").read_text()) == pair.tool.to_dict()
    assert json.loads((case / "verdicts.json").read_text())["sim"]["reason"] == "collision"
    assert (case / "task.json").is_file() and (case / "rollout.mp4").stat().st_size > 5_000
    assert rows[0].sim.video == f"disagreements/{pair.key}/rollout.mp4"


def test_single_form_takes_a_dataset_task_and_forms_exclude_each_other(split, cache, tmp_path, capsys):
    reader = open_split(split / "val")
    index = next(i for i in range(len(reader)) if bool(reader.labels[i][0]))
    ref = f"{split / 'val'}:{index}"
    assert parse_task_ref(ref) == (split / "val", index, 0) and parse_task_ref('{"scenario": "A"}') is None
    long_task = TaskSpec("B", (0.1, 0.4), tuple(Box.from_bounds(-0.45 + k * 0.3, 0.2, -0.2 + k * 0.3, 0.25)
                                                for k in range(3)))
    inline = json.dumps(long_task.to_dict())
    assert len(inline) > 255 and parse_task_ref(inline) is None  # longer than a file name may be: still JSON
    with pytest.raises(ConfigError, match="nowhere is not a finished dataset split \\(no such directory"):
        parse_task_ref("nowhere:3")
    with pytest.raises(ConfigError, match=f"it is a dataset root; give one of its splits, e.g. {split}/"):
        parse_task_ref(f"{split}:{index}")
    with pytest.raises(ConfigError, match="must be >= 0"):
        parse_task_ref(f"{split / 'val'}:-1")
    out = tmp_path / "v.json"
    assert cli_main(["--task", ref, "--out", str(out), "--cache-dir", cache]) == 0
    assert json.loads(out.read_text())["reason"] == "success"
    # mounted as a subcommand, as ``toolsynth validate`` does: extra namespace attributes are ignored
    top = argparse.ArgumentParser(prog="toolsynth")
    build_parser(top.add_subparsers(dest="command").add_parser("validate"))
    assert cli_run(top.parse_args(["validate", "--task", ref, "--given-only", "--cache-dir", cache])) == 0
    capsys.readouterr()
    assert cli_main(["--mesh", "x.stl", "--task", ref, "--data", str(split)]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli_main([]) == 2 and "--data DIR" in capsys.readouterr().err
    assert cli_main(["--task", '{"scenario": "A", "target": [0, 0.2]}']) == 2
    assert "--mesh FILE is required" in capsys.readouterr().err
    assert cli_main(["--n", "5"]) == 2 and "needs --data" in capsys.readouterr().err


def test_demo_hook_validates_all_and_writes_the_videos_asked_for(split, cache, tmp_path):
    reader = open_split(split / "val")
    pairs = [pair_at(reader, i) for i in (0, 5)]  # a feasible and an infeasible pair of type A
    items = [(p.task, tool_mesh(p.tool), p.pose) for p in pairs]
    items.append((pairs[0].task, "missing.obj", None))
    verdicts = demo_validate(items, str(tmp_path), cfg=ValidateConfig(hulls=HullConfig(cache_dir=cache)))
    assert verdicts[0].reason == "success" and not verdicts[1].success
    assert verdicts[2].reason == "error" and "does not exist" in verdicts[2].detail
    assert (tmp_path / "rollout.mp4").stat().st_size > 5_000
    assert len(json.loads((tmp_path / "verdicts.json").read_text())) == 3
    with pytest.raises(ConfigError, match=r"videos: items \[3\] do not exist; there are 3"):
        demo_validate(items, str(tmp_path), videos={0: "a.mp4", 3: "b.mp4"})  # refused before any rollout


def test_thin_handle_keeps_its_grasp_behind_the_boundary():
    # A 15.5 mm handle vanishes under the full 8 mm inset: the grasp must still land on it, far behind y_b.
    hook = ToolSpec("hook", 0.4688, 0.0155, 0.0187, 0.2518, "left")
    pose = Pose(0.04675, 0.0378, 0.0, (-0.13265, 0.2199))
    grasp = choose_grasp(footprint(hook), pose, 0.0, -hook.thickness / 2, (0.0, -0.45), 0.5)
    assert grasp.setback >= GraspConfig().boundary_clearance
