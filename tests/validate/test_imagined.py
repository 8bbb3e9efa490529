"""Imagined tools in sim: sidecars as ``toolsynth eval`` writes them, the share per method x type, the CLI form."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from models.tools import footprint, tool_mesh
from sim.feasibility import check
from sim.specs import Pose, TaskSpec, ToolSpec
from validate import ImaginedRun, ValidateConfig, cli_main, run_imagined
from validate.errors import ConfigError
from validate.hulls import HullConfig
from validate.imagined import load_entries, mesh_footprint, meshes_root
from validate.imagined_report import wilson
from validate.poses import PoseSearchConfig

STICK = ToolSpec("stick", 0.45, 0.03, 0.02)
HOOK = ToolSpec("hook", 0.40, 0.03, 0.02, 0.15, "right")
SHORT = ToolSpec("stick", 0.15, 0.03, 0.02)


def _export(folder: Path, index: int, task: TaskSpec, mesh, verdict: dict) -> None:
    """One imagined tool as ``learning.experiments.export_meshes`` writes it (a None mesh: no OBJ)."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = folder / f"{index:04d}_{task.scenario}"
    if mesh is not None:
        mesh.export(stem.with_suffix(".obj"))
    stem.with_suffix(".json").write_text(json.dumps({"task": task.to_dict(), "index": index, "verdict": verdict}))


@pytest.fixture(scope="module")
def eval_dir(tmp_path_factory) -> Path:
    """An evaluation output with two methods: three real tools, a flat (degenerate) mesh, a missing mesh."""
    root = tmp_path_factory.mktemp("eval")
    td = root / "meshes" / "task-driven"
    tools = [(0, TaskSpec("A", (0.1, 0.25)), STICK), (1, TaskSpec("B", (-0.05, 0.22)), HOOK),
             (2, TaskSpec("C", (0.2, 0.5)), SHORT)]
    for index, task, spec in tools:
        _export(td, index, task, tool_mesh(spec), check(task, footprint(spec)).to_dict())
    flat = tool_mesh(STICK)
    flat = trimesh.Trimesh(np.asarray(flat.vertices) * [1.0, 1.0, 0.0], flat.faces, process=False)
    pose = check(TaskSpec("A", (0.1, 0.25)), footprint(STICK)).pose
    claimed = {"feasible": True, "reason": "feasible", "pose": pose.to_dict(), "stats": {}}
    _export(td, 3, TaskSpec("D", (0.1, 0.25)), flat, claimed)
    _export(root / "meshes" / "random-walk", 0, TaskSpec("A", (0.1, 0.25)), None, claimed)
    (root / "meshes" / "random-walk" / "0001_B.json").write_text("{bad")  # a damaged sidecar
    (root / "table1.json").write_text(json.dumps({"checkpoints": {"task-driven": "td.pt"}, "n_imagination": 4}))
    return root


@pytest.fixture(scope="module")
def cfg(tmp_path_factory) -> ValidateConfig:
    return ValidateConfig(hulls=HullConfig(cache_dir=str(tmp_path_factory.mktemp("coacd"))),
                          search=PoseSearchConfig(retry_given_pose=True))


def test_shares_per_method_and_type_with_errors_and_a_video(eval_dir, cfg, tmp_path):
    entries = {e.key: e for e in load_entries(eval_dir)}
    assert [e.feasible_2d for e in entries.values()] == [True, True, False, True, True, False]
    assert entries["task-driven/0000_A"].pose == Pose.from_dict(
        json.loads((eval_dir / "meshes/task-driven/0000_A.json").read_text())["verdict"]["pose"])

    summary = run_imagined(ImaginedRun(str(eval_dir), out=str(tmp_path)), cfg)
    td, rw = summary["methods"]["task-driven"], summary["methods"]["random-walk"]
    assert td["all"]["imagined"] == 4 and td["all"]["feasible_2d"] == 3 and td["all"]["sim_run"] == 3
    assert td["A"]["sim_success"] == 1 and td["A"]["share"] == 1.0, summary["failures"]
    assert td["B"]["sim_success"] == 1, summary["failures"]
    assert td["C"]["feasible_2d"] == 0 and td["C"]["sim_run"] == 0 and td["C"]["share"] is None
    assert td["D"]["errors"] == 1 and td["D"]["share"] == 0.0 and td["D"]["sim_reasons"] == {"error": 1}
    assert td["all"]["share"] == pytest.approx(2 / 3) and td["all"]["share_validated"] == 1.0
    assert td["all"]["success_2d_and_sim"] == pytest.approx(2 / 4)
    assert rw["all"]["errors"] == 1 and rw["all"]["sim_success"] == 0
    errors = {e["key"]: e["detail"] for e in summary["errors"]}
    assert "degenerate" in errors["task-driven/0003_D"] and "missing" in errors["random-walk/0000_A"]
    assert "unreadable: JSONDecodeError" in errors["random-walk/0001_B"]  # listed, though its verdict is unknown
    assert rw["all"]["imagined"] == 2 and rw["all"]["sim_run"] == 1  # and not counted as a tool run

    report = json.loads((tmp_path / "imagined_sim.json").read_text())
    assert len(report["rows"]) == 6 and report["meta"]["eval_n_imagination"] == 4
    videos = [r["video"] for r in report["rows"] if r.get("video")]
    assert len(videos) == 2 and all((tmp_path / v).stat().st_size > 1000 for v in videos)  # max_videos=2
    md = (tmp_path / "imagined_sim.md").read_text()
    assert "| task-driven | **all** | 4 | 3 | 3 | 2 | 66.7% |" in md and "task-driven/0003_D" in md


def test_cli_form_methods_and_clear_errors(eval_dir, cfg, tmp_path, capsys):
    out = tmp_path / "rw"
    code = cli_main(["--imagined", str(eval_dir / "meshes"), "--methods", "random-walk", "--out", str(out),
                     "--workers", "1", "--cache-dir", cfg.hulls.cache_dir, "--quiet"])
    assert code == 0
    report = json.loads((out / "imagined_sim.json").read_text())
    assert report["meta"]["methods"] == ["random-walk"] and report["methods"]["random-walk"]["all"]["errors"] == 1
    assert "random-walk: 0 of 1" in capsys.readouterr().out
    assert cli_main(["--imagined", str(eval_dir), "--methods", "oracle"]) == 2
    assert "valid choices are ['task-driven', 'random-walk']" in capsys.readouterr().err
    assert cli_main(["--imagined", str(eval_dir), "--data", str(eval_dir)]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli_main(["--methods", "task-driven"]) == 2 and "needs --imagined DIR" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="holds no imagined tools"):
        meshes_root(tmp_path)
    assert meshes_root(eval_dir / "meshes" / "random-walk") == (eval_dir / "meshes", "random-walk")


def test_footprint_and_interval(tmp_path):
    tool_mesh(HOOK).export(tmp_path / "hook.obj")
    assert mesh_footprint(str(tmp_path / "hook.obj")).area == pytest.approx(footprint(HOOK).area, rel=1e-6)
    assert mesh_footprint(str(tmp_path / "none.obj")) is None
    lo, hi = wilson(8, 10)
    assert 0.49 < lo < 0.5 and 0.94 < hi < 0.95 and wilson(0, 0) is None


def test_methods_take_spaces_and_commas(eval_dir):
    from validate.cli import ValidateArgs, build_parser

    ns = build_parser().parse_args(["--imagined", str(eval_dir), "--methods", "task-driven,random-walk", "oracle"])
    assert ValidateArgs(**vars(ns)).methods_tuple() == ("task-driven", "random-walk", "oracle")
