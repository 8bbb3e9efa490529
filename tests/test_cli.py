"""Smoke tests of the console script's subcommands."""

import argparse
import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolsynth.cli import build_parser, main
from toolsynth.cliutil import (
    LOCK_FILE,
    add_dataclass_args,
    command_line,
    dataclass_from_args,
    json_object,
    lock_out,
    out_locks,
    reliable_interrupts,
)
from toolsynth.demo import CHECKPOINTS
from toolsynth.version import code_version


def test_demo_writes_a_report(tmp_path, capsys):
    sigmas = CHECKPOINTS / "task-driven-hardened-sigmas.pt"  # the default checkpoint's σ ensemble
    assert main(["demo", "--out", str(tmp_path / "demo"), "--sigmas", str(sigmas)]) == 0
    printed = capsys.readouterr().out.splitlines()
    report = (tmp_path / "demo" / "report.md").read_text()
    assert "verdicts.png" in report
    assert (tmp_path / "demo" / "verdicts.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert [t["scenario"] for t in summary["tasks"]] == list("ABCDE")
    for row in summary["verdicts"]:  # every demo task separates the toolkit
        assert 0 < sum(v["feasible"] for v in row) < len(row)
    imagined = summary["imagined"]  # the shipped hardened σ imagines in its stored principal coordinates
    assert len(imagined) == 5 and {r["space"] for r in imagined} == {"principal coordinates"}
    assert {r["sigmas"] for r in imagined} == {3} and "task-driven-hardened-sigmas.pt" in report  # and its σ ensemble
    # the README's claim, allowing one instance for float rounding on another CPU
    assert sum(r["verdict"]["feasible"] for r in imagined) >= 4
    assert "the task-driven model (task-driven-hardened.pt)" in report  # the variant the checkpoint records
    # every 2D-feasible imagined tool has its rollout video, and their last frames one sheet
    tried = [r for r in summary["sim"] if r["tool"].startswith("imagined")]
    assert len(tried) == sum(r["verdict"]["feasible"] for r in imagined)
    for r in tried:
        assert (tmp_path / "demo" / r["video"]).stat().st_size > 5_000 and f"[video]({r['video']})" in report
    assert sum(r["success"] for r in tried) >= len(tried) - 1  # the arm presses the button with them
    # the terminal's summary: a row per type with its imagined tool's steps and σ, and the robot's count
    rows = {line.split()[0]: line.split() for line in printed if line[:1] in "ABCDE" and line[1:2] == " "}
    assert [(int(rows[r["scenario"]][1]), float(rows[r["scenario"]][2])) for r in imagined] == \
        [(r["steps"], round(r["sigma"], 3)) for r in imagined]
    assert f"robot check: {sum(r['success'] for r in summary['sim'])} of {len(summary['sim'])} tools" in printed[-2]
    from PIL import Image

    sheet = Image.open(tmp_path / "demo" / "robot_check.png")
    assert sheet.height == 320 and sheet.width > len(tried) * 300 and "robot_check.png" in report


def test_demo_robot_check_of_a_mesh_it_cannot_take_leaves_no_video(tmp_path):
    from models.tools import footprint
    from sim.feasibility import check
    from sim.specs import TaskSpec, Verdict
    from toolsynth.demo import DEMO_TOOLS, validate_in_sim

    task = TaskSpec("A", (0.05, 0.3), ())
    proof = next(v for v in (check(task, footprint(t)) for _, t in DEMO_TOOLS) if v.feasible)
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 0.2 0 0\nv 0.2 0.03 0\nv 0 0.03 0\nf 1 2 3\nf 1 3 4\n")
    (tmp_path / "validate").mkdir()
    stale = [tmp_path / "validate" / "rollout_imagined_A.mp4", tmp_path / "robot_check.png"]
    for path in stale:  # an earlier run's
        path.write_bytes(b"old")
    rows = validate_in_sim([task], [[Verdict(False, "not tried")] * len(DEMO_TOOLS)], [{"verdict": proof.to_dict(), "mesh": "flat.obj"}], tmp_path)
    assert [(r["reason"], r["video"]) for r in rows] == [("error", None)]  # a verdict, no video, no crash
    assert not any(p.exists() for p in stale)


def test_data_build_all_builds_every_split_and_resumes(tmp_path, capsys):
    from sim.dataset.reader import find_splits
    from sim.dataset.splits import SPLITS

    args = ["data", "build", "--split", "all", "--out", str(tmp_path), "--n", "40", "--library", "40", "--quiet"]
    assert main(args) == 0
    assert sorted(d.name for d in find_splits(tmp_path)) == sorted(SPLITS)
    capsys.readouterr()
    assert main(args) == 0  # a second run finds every split built
    assert capsys.readouterr().out.count("built 0/") == len(SPLITS)


def test_demo_into_an_unwritable_place(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["demo", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc, where no file can be created")
@pytest.mark.parametrize("command", [["demo", "--out", "/proc/toolsynth/demo"],
                                     ["ensemble", "--checkpoint", "a.pt", "--members", "b.pt", "--out", "/proc/e.pt"],
                                     ["validate", "--task", "{}", "--mesh", "m.obj", "--out", "/proc/v.json"],
                                     ["validate", "--task", "{}", "--mesh", "m.obj", "--video", "/proc/v.mp4"]])
def test_an_out_path_that_cannot_be_written_is_refused_before_any_work(command, capsys):
    assert main(command) == 2
    assert f"{command[-2]} {command[-1]}: cannot write in /proc" in capsys.readouterr().err  # the flag named


def test_a_second_command_on_a_busy_out_folder_stops_at_once(tmp_path, capsys):
    import fcntl

    out = tmp_path / "run"
    out.mkdir()
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT)  # another process's lock, as lock_out takes it
    os.write(fd, b"toolsynth eval (pid 1)")
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    command = ["eval", "--checkpoints", "a.pt", "b.pt", "--data", str(tmp_path / "nodata"), "--out", str(out)]
    try:
        assert main(command) == 2
        err = capsys.readouterr().err
        assert f"--out {out}: toolsynth eval (pid 1) is writing there" in err
        assert "nodata" not in err  # refused before the command reads anything
    finally:
        os.close(fd)  # the other process ends: the lock goes with it
    assert main(command) == 2
    assert "nodata" in capsys.readouterr().err  # past the lock, to the command's own check
    assert (out / LOCK_FILE).read_bytes() == b""  # naming no process that has ended
    fd = os.open(out / LOCK_FILE, os.O_RDWR)  # and main gave its own lock back
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)
    deep = tmp_path / "new" / "a" / "b"
    assert main([*command[:-1], str(deep)]) == 2
    assert not (tmp_path / "new").exists()  # refused before any work: the folders the lock made are gone


def test_an_out_folder_that_cannot_be_locked_is_written_unlocked_with_a_warning(tmp_path, monkeypatch, caplog):
    import errno
    import fcntl

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)  # as on a network file system without a lock daemon
    with out_locks():
        lock_out(tmp_path / "run", "toolsynth eval")
    assert "cannot lock it (No locks available)" in caplog.text and (tmp_path / "run").is_dir()


def test_a_demo_given_a_wrong_sigma_file_writes_nothing(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--checkpoint", str(CHECKPOINTS / "task-driven.pt"),
                 "--sigmas", str(CHECKPOINTS / "task-driven-hardened-sigmas.pt")]) == 2
    assert "its ψ, ψ' and φ are not this checkpoint's" in capsys.readouterr().err and not out.exists()


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = capsys.readouterr().out
    listed = re.findall(r"^    ([a-z-]+)(?: {2,}\S|$)", out, flags=re.MULTILINE)  # "    name    its help", or help below
    assert listed == ["demo", "data", "train", "refine-decoder", "eval", "harden", "ensemble", "imagine", "validate",
                      "doctor"]


def test_the_packages_give_their_names_and_submodules_on_first_use():
    code = ("import sys\nimport learning, models, validate\nfrom learning import ImagineConfig, ModelConfig\n"
            "assert 'torch' not in sys.modules and 'trimesh' not in sys.modules\n"
            "assert models.tools.footprint is models.footprint and validate.hulls.DEFAULT_CACHE\n"
            "assert 'run_tool' in dir(validate) and learning.ToolSynthModel.__name__ == 'ToolSynthModel'\n"
            "from sim.dataset import SPLITS, BuildConfig, SplitReader\nassert SPLITS['val'].n_default == 2500\n"
            "try:\n    models.no_such_name\nexcept AttributeError as exc:\n    print(exc)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "module 'models' has no attribute 'no_such_name'"


def test_top_level_help_loads_no_subcommand_modules():
    code = ("import sys\nfrom toolsynth.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'mujoco', 'dm_control', 'learning', 'validate') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "COMMAND" in out and out.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("command", [["demo"], ["data", "build"], ["train"], ["eval"], ["harden"], ["ensemble"],
                                     ["refine-decoder"], ["imagine"], ["validate"]])
def test_a_subcommands_help_imports_no_torch_and_no_mesh_library(command):
    """Each subcommand's flags come from config modules that import neither torch, MuJoCo nor the
    mesh, decomposition and IK libraries, so its --help answers without loading them."""
    code = (f"import sys\nfrom toolsynth.cli import main\ntry:\n    main({[*command, '--help']!r})\nexcept SystemExit:\n"
            "    pass\nprint(sorted(m for m in ('torch', 'mujoco', 'dm_control', 'trimesh', 'coacd', 'mink', 'matplotlib')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "usage:" in out and out.strip().splitlines()[-1] == "[]"


def test_only_the_named_subcommand_gets_its_arguments():
    parser = build_parser(only="doctor")
    assert parser.parse_args(["doctor"]).func.__name__ == "cmd_doctor"
    assert not hasattr(parser.parse_args(["eval"]), "func")  # eval's flags, required ones too, not loaded
    with pytest.raises(SystemExit):
        build_parser(only="eval").parse_args(["eval"])  # loaded: --checkpoints is required


@pytest.mark.parametrize("command", [["demo"], ["data", "build"], ["data", "info"], ["data", "show"], ["train"],
                                     ["eval"], ["harden"], ["ensemble"], ["refine-decoder"], ["imagine"],
                                     ["validate"], ["doctor"]])
def test_every_subcommand_help_renders(command, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out and "``" not in out  # the docstrings' markup is not shown


@pytest.mark.parametrize("value", ["foo", "EGL"])  # dm_control compares the value as written
def test_a_mujoco_gl_that_mujoco_does_not_know_is_an_error_not_a_traceback(value, monkeypatch, capsys):
    monkeypatch.setenv("MUJOCO_GL", value)
    assert main(["data", "info", "no-such-dataset"]) == 2  # before the command runs
    assert f"MUJOCO_GL={value!r} is not a value MuJoCo and dm_control both take; valid values are egl, osmesa, glfw" \
        in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # which needs no renderer, as --help
        main(["--version"])
    assert exc.value.code == 0 and "toolsynth " in capsys.readouterr().out


def test_rendering_turned_off_runs_commands_that_do_not_render_and_says_why_the_others_fail():
    env = {**os.environ, "MUJOCO_GL": "disable"}
    run = [sys.executable, "-m", "toolsynth.cli"]
    assert subprocess.run([*run, "--version"], check=False, env=env, capture_output=True).returncode == 0
    doctor = subprocess.run([*run, "doctor"], check=False, env=env, capture_output=True, text=True)
    assert doctor.returncode == 2 and "MUJOCO_GL='disable' turns rendering off" in doctor.stderr
    assert "mujoco " in doctor.stdout and "torch " in doctor.stdout  # the versions, most wanted just then


def test_output_piped_into_a_reader_that_stopped_ends_quietly(small_dataset):
    read_end, write_end = os.pipe()
    os.close(read_end)  # as `| head` does once it has its lines
    try:
        info = subprocess.run([sys.executable, "-m", "toolsynth.cli", "data", "info", str(small_dataset[0])],
                              stdout=write_end, stderr=subprocess.PIPE, text=True, check=False)
    finally:
        os.close(write_end)
    assert info.returncode == 141 and "Traceback" not in info.stderr and "Broken pipe" not in info.stderr


def test_verbose_logs_our_modules_at_debug_and_the_libraries_at_warning(small_dataset):
    import logging

    assert main(["-v", "data", "info", str(small_dataset[0] / "val"), "--no-verify"]) == 0
    assert logging.getLogger("learning").level == logging.DEBUG
    assert logging.getLogger("matplotlib").getEffectiveLevel() == logging.WARNING
    assert main(["data", "info", str(small_dataset[0] / "val"), "--no-verify"]) == 0
    assert logging.getLogger("learning").level == logging.INFO


@pytest.mark.parametrize("command", [["train"], ["eval", "--checkpoints", "td.pt"], ["harden", "--checkpoint", "td.pt"],
                                     ["imagine", "--checkpoint", "td.pt"]])
def test_a_missing_data_folder_is_named_with_its_flag(command, tmp_path, capsys):
    assert main([*command, "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "out")]) == 2
    assert f"error: --data {tmp_path / 'nope'}: no such directory" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before any work


def test_doctor(capsys):
    assert main(["doctor"]) == 0
    assert "rendered" in capsys.readouterr().out


def test_train_eval_imagine_end_to_end(small_dataset, tiny_run, tmp_path, capsys):
    root = small_dataset[0]
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    assert td.exists() and tu.exists()
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(out),
                 "--n", "5", "--max-steps", "20", "--strips", "2", "--workers", "2"]) == 0
    table = json.loads((out / "table1.json").read_text())
    for method in ("task-driven", "task-unaware", "random-walk", "oracle"):
        assert table["imagination"][method]["total"]["n"] == 5
    for variant in ("task-driven", "task-unaware"):
        assert table["selection"][variant]["total"]["n"] == 5
    assert table["imagination"]["oracle"]["total"]["mean"] == 1.0  # every imagination task is solvable
    assert 0 < table["peak_memory_gb"] < 8
    assert table["code_version"] == code_version()  # the code that made the table, beside its settings
    md = (out / "table1.md").read_text()
    assert "Img. task-driven" in md and (out / "table1.png").stat().st_size > 0
    assert "adam steps on σ's gradient and the random walk's Gaussian draws scaled per dimension by lr |∂L/∂z_T|" in md
    sidecars = [json.loads(p.read_text()) for p in (out / "meshes" / "task-driven").glob("*.json")]
    assert len(sidecars) == 5 and all(0 <= s["sigma"] <= 1 and 0 <= s["steps"] <= 20 for s in sidecars)
    given = table["imagination"]["task-driven"]["success_given_reached"]
    assert given["reached"]["n"] == sum(s["sigma_reached"] for s in sidecars) == 5 - given["not_reached"]["n"]
    assert given["reached"]["successes"] + given["not_reached"]["successes"] == \
        table["imagination"]["task-driven"]["total"]["successes"]
    assert (out / "evolution_task-driven.png").exists() and (out / "sigma_random-walk.png").exists()
    outcome = {}  # method -> instance -> passed the 2D check
    for m in ("task-driven", "task-unaware", "random-walk"):
        sides = [json.loads(f.read_text()) for f in (out / "meshes" / m).glob("*.json")]
        outcome[m] = {side["index"]: side["verdict"]["feasible"] for side in sides}
    assert [(d["a"], d["b"]) for d in table["paired"]] == [("task-driven", "task-unaware"),
                                                            ("task-unaware", "random-walk"),
                                                            ("task-driven", "random-walk")]
    for d in table["paired"]:  # the same instances, counted where only one of the two methods succeeded
        a, b = outcome[d["a"]], outcome[d["b"]]
        assert d["total"]["a_only"] == sum(a[i] and not b[i] for i in a) and d["total"]["n"] == 5
        assert d["total"]["b_only"] == sum(b[i] and not a[i] for i in a)
    assert "task-driven − task-unaware" in (out / "table1.md").read_text()
    # the robot check reads what eval exported, as eval wrote it
    sim = tmp_path / "sim"
    assert main(["validate", "--imagined", str(out), "--methods", "task-driven", "--per-type", "1", "--out", str(sim),
                 "--cache-dir", str(tmp_path / "coacd")]) == 0
    rows = json.loads((sim / "imagined_sim.json").read_text())["rows"]
    assert {r["index"]: r["feasible_2d"] for r in rows} == outcome["task-driven"]
    im = tmp_path / "imagine"
    capsys.readouterr()
    assert main(["imagine", "--checkpoint", str(td), "--data", str(root / "test-imagination"), "--index", "1",
                 "--out", str(im), "--max-steps", "10"]) == 0
    verdict = json.loads((im / "verdict.json").read_text())
    assert verdict["steps"] <= 10 and "reason" in verdict["verdict"]
    assert json.loads(capsys.readouterr().out.split("\nwrote")[0].split("\nthe warm start")[0])[
        "warm_start_feasible"] == verdict["warm_start_verdict"]["feasible"]
    from sim.dataset.reader import SplitReader

    with SplitReader(root / "test-selection") as sel:  # another of a task's three tools as the warm start
        third = sel.tool_spec(int(sel.tool_ids[0][2])).to_dict()
    slot = tmp_path / "imagine-slot"
    assert main(["imagine", "--checkpoint", str(td), "--data", str(root / "test-selection"), "--slot", "2",
                 "--out", str(slot), "--max-steps", "2"]) == 0
    assert json.loads((slot / "tool.json").read_text()) == third
    assert main(["imagine", "--checkpoint", str(td), "--data", str(root / "test-selection"), "--slot", "3",
                 "--out", str(slot)]) == 2
    assert "--slot 3 out of range: task 0" in capsys.readouterr().err
    assert main(["imagine", "--checkpoint", str(td), "--task", str(im / "task.json"), "--tool", str(im / "tool.json"),
                 "--slot", "1", "--out", str(slot)]) == 2  # a slot of no dataset
    assert "--index and --slot pick a task and tool of --data" in capsys.readouterr().err
    assert (im / "imagined.obj").stat().st_size > 1000
    assert json.loads((im / "task.json").read_text()) == verdict["task"]  # for toolsynth validate --task
    assert (im / "pose.json").exists() == verdict["verdict"]["feasible"]
    inputs, again = im / "inputs", tmp_path / "imagine-from-images"  # the same instance from its images
    images = ["--task-image", str(inputs / "task.png"), "--tool-image", str(inputs / "tool_view.png")]
    assert main(["imagine", "--checkpoint", str(td), *images, "--tool-silhouette", str(inputs / "tool_silhouette.png"),
                 "--out", str(again), "--max-steps", "10"]) == 0
    from_images = json.loads((again / "verdict.json").read_text())
    assert from_images["task_source"] == "image" and from_images["task"]["scenario"] == verdict["task"]["scenario"]
    assert (from_images["sigma"], from_images["steps"]) == (verdict["sigma"], verdict["steps"])  # the same inputs
    assert np.allclose(from_images["task"]["target"], verdict["task"]["target"], atol=1 / 128)
    assert not (again / "tool.json").exists()  # the tool came as images: no spec to write
    specs = tmp_path / "imagine-from-specs"  # and again from the specs the first run wrote
    assert main(["imagine", "--checkpoint", str(td), "--task", str(im / "task.json"), "--tool", str(im / "tool.json"),
                 "--out", str(specs), "--max-steps", "10"]) == 0
    from_specs = json.loads((specs / "verdict.json").read_text())
    assert (from_specs["sigma"], from_specs["steps"]) == (verdict["sigma"], verdict["steps"])
    assert main(["imagine", "--checkpoint", str(td), *images, "--out", str(again)]) == 2  # the mask is missing
    import imageio.v3 as iio

    big_mask = tmp_path / "mask256.png"  # a mask of another size than the view
    iio.imwrite(big_mask, np.repeat(np.repeat(iio.imread(inputs / "tool_silhouette.png"), 2, 0), 2, 1))
    assert main(["imagine", "--checkpoint", str(td), *images, "--tool-silhouette", str(big_mask),
                 "--out", str(again)]) == 2
    assert main(["imagine", "--checkpoint", str(td), *images, "--tool-silhouette", str(big_mask),
                 "--out", str(big_mask)]) == 2  # --out is a file: refused before any work
    both = ["--data", str(root / "val"), *images[:2]]  # a dataset task and a task image at once
    assert main(["imagine", "--checkpoint", str(td), *both, "--out", str(again)]) == 2
    recon = tiny_run / "recon" / "final.pt"  # ψ and ψ' trained, σ not: nothing to imagine against
    capsys.readouterr()
    assert main(["imagine", "--checkpoint", str(recon), "--task", str(im / "task.json"), "--tool", str(im / "tool.json"),
                 "--out", str(tmp_path / "from-recon")]) == 2
    assert "a 'recon' checkpoint; expected one of ['task-driven', 'task-unaware']" in capsys.readouterr().err


def test_eval_on_val_with_a_latent_region(small_dataset, tiny_run, tmp_path):
    """Settings are studied on val's infeasible items, without the test splits."""
    from sim.dataset.reader import SplitReader

    root = small_dataset[0]
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    out = tmp_path / "eval-val"
    stale = [out / "meshes" / "task-driven" / "9999_E.json", out / "meshes" / "random-walk" / "0001_A.obj",
             out / "evolution_random-walk.png", out / "sigma_oracle.png"]  # an earlier run's, of other methods too
    for path in stale:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("{}")
    mine = out / "notes.txt"  # not eval's
    mine.write_text("kept")
    assert main(["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(out), "--n", "5",
                 "--max-steps", "20", "--strips", "0", "--imagination-split", "val", "--no-selection",
                 "--methods", "task-driven", "--latent-region", "0.9", "--optimizer", "sgd"]) == 0
    table = json.loads((out / "table1.json").read_text())
    assert set(table["imagination"]) == {"task-driven"} and table["selection"] == {}
    assert not any(p.exists() for p in stale) and mine.read_text() == "kept"
    assert 1 <= table["imagination"]["task-driven"]["latent_region_dims"] <= 32
    val = SplitReader(root / "val")
    for sidecar in (out / "meshes" / "task-driven").glob("*.json"):
        assert val.labels[json.loads(sidecar.read_text())["index"]][0] == 0  # started from infeasible tools
    md = (out / "table1.md").read_text()
    assert "n/a" in md and "val: sgd steps on σ's gradient, lr" in md and "random walk's" not in md
    with pytest.raises(SystemExit) as exc:  # argparse refuses a method it does not know
        main(["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(out),
              "--methods", "genetic"])
    assert exc.value.code == 2
    assert main(["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(out),
                 "--no-selection", "--no-imagination"]) == 2  # nothing to run
    assert main(["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(out),
                 "--workers", "0"]) == 2
    for refused in (["--data", str(tmp_path / "no-data")], ["--data", str(root), "--sigmas", str(td)]):
        assert main(["eval", "--checkpoints", str(td), str(tu), *refused, "--out", str(out)]) == 2
        assert (out / "table1.json").is_file() and any((out / "meshes" / "task-driven").glob("*.json"))  # kept
    principal = ["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--out", str(tmp_path / "pc"),
                 "--n", "5", "--max-steps", "20", "--strips", "1", "--imagination-split", "val", "--no-selection",
                 "--methods", "task-unaware", "--latent-space", "principal"]
    assert main(principal) == 2  # principal coordinates need a variance share
    assert main([*principal, "--latent-region", "1", "--lr", "0.1"]) == 0
    table = json.loads((tmp_path / "pc" / "table1.json").read_text())
    assert table["imagination"]["task-unaware"]["total"]["n"] == 5
    assert "principal coordinates" in (tmp_path / "pc" / "table1.md").read_text()
    checked = tmp_path / "checked"  # the 2D check on the way, every step: it stops what it accepts
    assert main([*principal, "--latent-region", "1", "--lr", "0.1", "--max-steps", "200", "--verify-every", "1",
                 "--verify-margin", "0.002", "--out", str(checked)]) == 0
    row = json.loads((checked / "table1.json").read_text())["imagination"]["task-unaware"]
    sidecars = [json.loads(p.read_text()) for p in (checked / "meshes" / "task-unaware").glob("*.json")]
    stopped = [s for s in sidecars if s["verified_on_the_way"]]
    assert row["verified"] == len(stopped) / 5 and all(s["verdict"]["feasible"] for s in stopped)
    assert all(s["steps"] == 200 or s["sigma_reached"] for s in sidecars if not s["verified_on_the_way"])
    md = (checked / "table1.md").read_text()
    assert "the 2D check, run every step with every obstacle grown by 2 mm, accepts the decoded tool" in md
    assert f"of those the 2D check stopped (N {len(stopped)})" in md


def test_eval_warns_of_a_train_split_the_checkpoints_were_not_trained_on(small_dataset, tiny_run, tmp_path, capsys):
    root, other = small_dataset[0], tmp_path / "other"
    (other / "train").mkdir(parents=True)
    (other / "val").symlink_to(root / "val")
    manifest = json.loads((root / "train" / "manifest.json").read_text())
    (other / "train" / "manifest.json").write_text(json.dumps(manifest | {"fingerprint": "f" * 64}))
    td = tiny_run / "task-driven" / "best.pt"
    run = ["eval", "--checkpoints", str(td), "--n", "5", "--max-steps", "2", "--strips", "0", "--no-selection",
           "--methods", "task-driven", "--imagination-split", "val"]
    assert main([*run, "--data", str(other), "--out", str(tmp_path / "a")]) == 0
    assert f"{td} was trained on data {manifest['fingerprint'][:12]}, not on {other}/train (ffffffffffff)" in \
        capsys.readouterr().err
    assert main([*run, "--data", str(root), "--out", str(tmp_path / "b")]) == 0
    assert "was trained on data" not in capsys.readouterr().err


def test_selection_on_mirror_images(small_dataset, tiny_run, tmp_path):
    """Selection alone (--no-imagination), scored on each pair and its mirror image: the mirrored
    scores are the same whichever way round the inputs come, so task and tool are flipped together."""
    import torch
    from torch.utils.data import Dataset

    from learning.checkpoint import load_model
    from learning.selection import select_tools
    from sim.dataset.torch_data import ToolTaskDataset

    root = small_dataset[0]
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    out, only = tmp_path / "sel", tmp_path / "selection-only"  # selection needs no imagination split
    only.mkdir()
    (only / "test-selection").symlink_to(root / "test-selection")
    assert main(["eval", "--checkpoints", str(td), str(tu), "--data", str(only), "--out", str(out),
                 "--no-imagination", "--selection-mirror"]) == 0
    table = json.loads((out / "table1.json").read_text())
    assert table["imagination"] == {} and table["selection"]["task-driven"]["total"]["n"] == 15
    assert "mirror image" in (out / "table1.md").read_text()

    class Flipped(Dataset):
        def __init__(self, base):
            self.base = base

        def __len__(self):
            return len(self.base)

        def __getitem__(self, i):
            item = dict(self.base[i])
            for k in ("task_image", "view_rgb", "view_sil"):
                item[k] = item[k].flip(-1)
            return item

    model, _ = load_model(td)
    sel = ToolTaskDataset(root / "test-selection")
    plain, flipped = select_tools(model, sel, mirror=True), select_tools(model, Flipped(sel), mirror=True)
    assert torch.allclose(torch.tensor(plain["probs"]), torch.tensor(flipped["probs"]), atol=1e-6)
    chosen = select_tools(model, sel)
    once = torch.tensor(chosen["probs"])
    assert not torch.allclose(once, torch.tensor(select_tools(model, Flipped(sel))["probs"]), atol=1e-6)
    # the pick is σ's most likely tool, right when the dataset labels it feasible
    assert chosen["chosen"] == once.argmax(1).tolist()
    assert chosen["correct"] == [bool(sel[i]["label"][c]) for i, c in enumerate(chosen["chosen"])]
    item = sel[0]  # σ's success probability of each of task 0's tools, from its input views
    with torch.no_grad():
        direct = model.success_probability(model.encode_task(item["task_image"][None].expand(3, -1, -1, -1)),
                                           model.encode_tool(item["view_rgb"][:, 0], item["view_sil"][:, 0]))
    assert torch.allclose(direct, once[0], atol=1e-5)


def test_a_stopped_eval_resumes_with_the_methods_it_finished(small_dataset, tiny_run, tmp_path, monkeypatch):
    from learning import experiments

    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    args = ["eval", "--checkpoints", str(td), str(tu), "--data", str(small_dataset[0]), "--n", "5", "--max-steps",
            "20", "--strips", "1", "--methods", "task-driven", "random-walk", "oracle"]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    whole = json.loads((tmp_path / "whole" / "table1.json").read_text())
    judge_all = experiments.judge_all
    judged: list[int] = []

    def stopping(*a, **k):  # kills while tools are judged: twice at task-driven's, then at the random walk's
        judged.append(1)
        if len(judged) in (1, 2, 4):
            raise KeyboardInterrupt
        return judge_all(*a, **k)

    out = tmp_path / "stopped"
    monkeypatch.setattr(experiments, "judge_all", stopping)
    assert main([*args, "--out", str(out)]) == 130  # "interrupted; re-run the same command to resume"
    partial = json.loads((out / "partial.json").read_text())
    assert partial["outcomes"] == {} and "selection_s" in partial["timings"]
    assert main([*args, "--out", str(out)]) == 130  # stopped again before any method finished: selection kept
    assert json.loads((out / "partial.json").read_text())["timings"] == partial["timings"]
    assert main([*args, "--out", str(out)]) == 130
    partial = json.loads((out / "partial.json").read_text())
    assert list(partial["outcomes"]) == ["task-driven"] and "selection_s" in partial["timings"]
    assert not (out / "table1.json").exists() and any((out / "meshes" / "task-driven").glob("*.obj"))
    monkeypatch.setattr(experiments, "judge_all", judge_all)
    imagined: list[int] = []
    imagine_in_region = experiments.imagine_in_region
    monkeypatch.setattr(experiments, "imagine_in_region", lambda *a, **k: imagined.append(1) or imagine_in_region(*a, **k))
    assert main([*args, "--out", str(out), "--workers", "2"]) == 0  # --workers changes no result: resumed
    table = json.loads((out / "table1.json").read_text())
    assert imagined == [1] and table["resumed"] == ["selection", "task-driven"]  # only the random walk ran again
    assert "resumed: selection, task-driven came from the stopped run" in (out / "table1.md").read_text()
    for part in ("selection", "imagination", "paired", "n_selection", "n_imagination"):
        assert table[part] == whole[part], part
    assert not (out / "partial.json").exists() and any((out / "meshes" / "task-driven").glob("*.obj"))
    (out / "partial.json").write_text(json.dumps({**partial, "resume_key": "another run"}))
    assert main([*args, "--out", str(out)]) == 0 and imagined == [1, 1, 1]  # another run's: evaluated anew
    assert "resumed" not in json.loads((out / "table1.json").read_text())


def test_eval_rejects_wrong_checkpoints(tiny_run, small_dataset, tmp_path, capsys):
    recon = tiny_run / "recon" / "final.pt"
    assert main(["eval", "--checkpoints", str(recon), str(recon), "--data", str(small_dataset[0]),
                 "--out", str(tmp_path)]) == 2
    assert "recon" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["eval", "--checkpoints", str(bad), str(bad), "--data", str(small_dataset[0]),
                 "--out", str(tmp_path)]) == 2
    assert "bad.pt" in capsys.readouterr().err
    capsys.readouterr()
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    only_td = f"--methods task-unaware needs a task-unaware checkpoint; --checkpoints holds task-driven ({td})"
    for given, said in (([td], only_td), ([tu, tu], "are both task-unaware checkpoints")):
        assert main(["eval", "--checkpoints", *map(str, given), "--data", str(small_dataset[0]),
                     "--out", str(tmp_path / "x")]) == 2
        assert said in capsys.readouterr().err
    for flags, said in ((["--n", "3"], "--n must be 0 (every instance) or a multiple of 5"),
                        (["--lr", "-1"], "--lr must be positive"),
                        (["--random-walk-scale", "matched", "--max-steps", "-1"], "--max-steps must be an int >= 0")):
        assert main(["eval", "--checkpoints", str(bad), str(bad), "--data", str(small_dataset[0]),
                     "--out", str(tmp_path / "x"), *flags]) == 2
        assert said in capsys.readouterr().err  # before any checkpoint is read


def test_imagine_with_the_shipped_hardened_checkpoint_uses_its_coordinates(tmp_path):
    from sim.specs import Box, TaskSpec, ToolSpec
    from toolsynth.demo import CHECKPOINTS

    task = TaskSpec("C", (0.0, 0.4), (Box.from_bounds(-0.2, 0.34, 0.2, 0.37, 0.12),))
    tool = ToolSpec("stick", 0.3, 0.03, 0.02)
    out = tmp_path / "im"
    assert main(["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven-hardened.pt"), "--task",
                 json.dumps(task.to_dict()), "--tool", json.dumps(tool.to_dict()), "--out", str(out),
                 "--max-steps", "30"]) == 0
    summary = json.loads((out / "verdict.json").read_text())
    assert summary["space"] == "principal coordinates" and summary["lr"] == 0.1
    assert not summary["warm_start_verdict"]["feasible"]  # a stick cannot reach round the wall
    # the video: one frame per recorded step up to the stop (the strip's steps and video_steps), then the last held
    import imageio.v2 as imageio

    from learning.figures import video_steps

    stop = summary["steps"]
    recorded = {s for s in video_steps(30) if s <= stop} | {stop}
    frames = imageio.mimread(out / "evolution.mp4", memtest=False)
    assert len(frames) == len(recorded) + 15 and frames[0].shape == (608, 512, 3)
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 0.5  # the tool changed


def test_imagine_stops_once_the_2d_check_accepts_the_tool_when_asked(tmp_path, capsys):
    from sim.specs import Box, TaskSpec, ToolSpec

    task = TaskSpec("C", (0.0, 0.4), (Box.from_bounds(-0.2, 0.34, 0.2, 0.37, 0.12),))
    run = ["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven-hardened.pt"), "--task", json.dumps(task.to_dict()),
           "--tool", json.dumps(ToolSpec("stick", 0.3, 0.03, 0.02).to_dict()), "--max-steps", "300"]
    assert main([*run, "--out", str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain" / "verdict.json").read_text())
    assert main([*run, "--out", str(tmp_path / "checked"), "--verify-every", "10"]) == 0
    checked = json.loads((tmp_path / "checked" / "verdict.json").read_text())
    # σ stays below γ for all 300 steps, yet the tool passes long before: the check stops it there
    assert plain["verified_on_the_way"] is None and plain["steps"] == 300 and plain["verdict"]["feasible"]
    assert checked["verified_on_the_way"] and checked["verdict"]["feasible"] and not checked["sigma_reached"]
    assert checked["steps"] % 10 == 0 and checked["steps"] < 300 and checked["sigma"] < plain["sigma"]
    assert '"verified_on_the_way": true' in capsys.readouterr().out
    # the wall grown by 5 cm covers the button: no tool passes on the way, and the run is the plain one
    assert main([*run, "--out", str(tmp_path / "room"), "--verify-every", "10", "--verify-margin", "0.05"]) == 0
    room = json.loads((tmp_path / "room" / "verdict.json").read_text())
    assert room["verified_on_the_way"] is False and room["steps"] == 300 and room["sigma"] == plain["sigma"]
    assert room["verdict"] == plain["verdict"]  # judged on the task as it is
    assert main([*run, "--out", str(tmp_path / "x"), "--verify-margin", "0.005"]) == 2  # no check to grow them for
    assert "give --verify-every too" in capsys.readouterr().err
    from learning.checkpoint import load_variant
    from learning.errors import LearningError
    from learning.latent import imagine_from_images

    model, ck = load_variant(CHECKPOINTS / "task-driven-hardened.pt")
    images = (np.zeros((1, 128, 128, 3), np.uint8), np.zeros((1, 128, 128), np.uint8), np.zeros((1, 128, 128, 3), np.uint8))
    with pytest.raises(LearningError, match="one task per pair to judge the tools on: 1 pairs, no tasks"):
        imagine_from_images(model, ck, *images, verify_every=10)


def test_imagine_with_robot_tries_the_accepted_tool_with_the_arm(tmp_path, capsys):
    from sim.specs import TaskSpec, ToolSpec
    from validate.verdict import REASONS

    task = TaskSpec("A", (0.05, 0.3), ())
    tool = ToolSpec("stick", 0.15, 0.03, 0.02)  # too short to reach the target behind the boundary
    out = tmp_path / "im"
    assert main(["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven-hardened.pt"), "--task",
                 json.dumps(task.to_dict()), "--tool", json.dumps(tool.to_dict()), "--out", str(out),
                 "--max-steps", "300", "--robot"]) == 0
    summary = json.loads((out / "verdict.json").read_text())
    assert not summary["warm_start_verdict"]["feasible"] and summary["verdict"]["feasible"]
    robot = json.loads((out / "robot.json").read_text())
    assert robot == summary["robot"] and robot["reason"] in REASONS and robot["video"] == "robot.mp4"
    assert robot["reason"] != "error" and robot["success"] == (robot["reason"] == "success")  # a rollout ran
    import imageio

    with imageio.get_reader(out / "robot.mp4") as video:  # the rollout, frame by frame
        assert video.count_frames() > 10 and video.get_data(0).std() > 0
    assert f"robot check: {'success' if robot['success'] else 'failure'}" in capsys.readouterr().out
    assert main(["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven-hardened.pt"), "--task",
                 json.dumps(task.to_dict()), "--tool", json.dumps(tool.to_dict()), "--out", str(out),
                 "--max-steps", "0"]) == 0  # no imagination: the warm start fails, nothing of the robot is left
    assert not (out / "robot.json").exists() and not (out / "pose.json").exists()


def test_imagine_names_a_missing_spec_file(tmp_path, capsys):
    assert main(["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven-hardened.pt"), "--task",
                 str(tmp_path / "task.json"), "--tool", "{}", "--out", str(tmp_path / "im")]) == 2
    assert "task.json: no such file" in capsys.readouterr().err


def test_nested_config_flags_overlay_a_base():
    from learning.train import TrainConfig

    parser = argparse.ArgumentParser()
    add_dataclass_args(parser, TrainConfig, base=TrainConfig())
    ns = parser.parse_args(["--variant", "task-driven", "--batch-size", "8", "--no-tensorboard",
                            "--model-tool-encoder-channels", "16", "32", "64", "64"])
    got = dataclass_from_args(TrainConfig, ns, TrainConfig())
    assert got.variant == "task-driven" and got.batch_size == 8 and got.tensorboard is False
    assert got.model.tool_encoder.channels == (16, 32, 64, 64) and got.lr == 1e-4
    tiny = TrainConfig.tiny("runs/t")
    over_tiny = dataclass_from_args(TrainConfig, parser.parse_args(["--lr", "0.001"]), tiny)
    assert over_tiny == dataclasses.replace(tiny, lr=0.001)  # flags not given keep the base's values
    helps = {a.dest: a.help for a in parser._actions}
    assert "(default: 5000)" in helps["predictor_steps"] and "(default: 0.0001)" in helps["lr"]
    assert f"(default: {TrainConfig().model.sigma_ndc})" in helps["model_sigma_ndc"]  # nested configs' defaults
    with pytest.raises(SystemExit):  # choices are checked by the parser, which names them
        parser.parse_args(["--variant", "all"])


def test_flags_of_fields_without_a_default_are_required(capsys):
    @dataclasses.dataclass(frozen=True)
    class Args:
        """Attributes:
          data: where the data is.
          sizes: sizes, several.
        """

        data: Path
        sizes: tuple[int, ...] = (1, 2)
        note: str | None = None

    parser = argparse.ArgumentParser()
    add_dataclass_args(parser, Args)
    with pytest.raises(SystemExit):
        parser.parse_args([])
    assert "--data" in capsys.readouterr().err
    assert dataclass_from_args(Args, parser.parse_args(["--data", "d"])) == Args(Path("d"))
    assert dataclass_from_args(Args, parser.parse_args(["--data", "d", "--sizes", "3", "--note", "x"])) == \
        Args(Path("d"), (3,), "x")
    helps = {a.dest: a.help for a in parser._actions}
    assert helps["data"] == "where the data is." and helps["sizes"] == "sizes, several. (default: 1 2)"


def test_fields_without_a_flag_type_are_refused_when_the_parser_is_built():
    @dataclasses.dataclass(frozen=True)
    class Inner:
        k: int = 1

    @dataclasses.dataclass(frozen=True)
    class Pair:
        pair: tuple[int, float] = (1, 0.5)

    @dataclasses.dataclass(frozen=True)
    class Maybe:
        inner: Inner | None = None

    @dataclasses.dataclass(frozen=True)
    class Switch:
        on: bool
        xy: tuple[float, float] = (0.0, 1.0)

    for cls, why in ((Pair, "Pair.pair: no command-line flag for a field of type"),
                     (Maybe, "Maybe.inner: a nested config needs a default instance")):
        with pytest.raises(TypeError, match=why):
            add_dataclass_args(argparse.ArgumentParser(), cls)
    parser = argparse.ArgumentParser()
    add_dataclass_args(parser, Switch)
    with pytest.raises(SystemExit):  # a switch without a default is required too
        parser.parse_args([])
    assert dataclass_from_args(Switch, parser.parse_args(["--no-on", "--xy", "2", "3"])) == Switch(False, (2.0, 3.0))
    with pytest.raises(SystemExit):  # a fixed-length tuple takes exactly its length
        parser.parse_args(["--on", "--xy", "2"])


def test_command_line_quotes_what_a_shell_would_lose():
    line = command_line(["benchmarks/mirror_probe.py", "--imagine", "", "--out", "a b.json"])
    assert line == "python benchmarks/mirror_probe.py --imagine '' --out 'a b.json'"


def test_a_json_flag_takes_a_file_or_the_object_and_names_what_else_it_got(tmp_path):
    spec = {"scenario": "A", "target": [0.1, 0.3], "obstacles": [], "note": "x" * 300}
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    (tmp_path / "spec.txt").write_text(json.dumps(spec))
    inline = json.dumps(spec)  # longer than a file name may be
    for value in (str(tmp_path / "spec.json"), str(tmp_path / "spec.txt"), inline):
        assert json_object(value, "--task") == spec
    missing = "typo.json: no such file; give a .json file or an inline JSON object or SPLIT_DIR:INDEX"
    for value, said in ((str(tmp_path / "typo.json"), missing), ("{'a': 1}", "not valid JSON"),
                        ("[1, 2]", "must hold a JSON object of the spec's fields, got list")):
        with pytest.raises(KeyError, match=said):
            json_object(value, "--task", KeyError, " or SPLIT_DIR:INDEX")


def test_help_keeps_a_default_explained_after_a_semicolon(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["imagine", "--help"])
    assert "the step size it was hardened with" in " ".join(capsys.readouterr().out.split())


def test_help_keeps_a_continuation_line_that_reads_like_a_field(capsys):
    with pytest.raises(SystemExit):  # EvalConfig's latent_space text wraps onto "given: the hardened ..."
        build_parser().parse_args(["eval", "--help"])
    assert "Not given: the hardened checkpoints' own, else z." in " ".join(capsys.readouterr().out.split())


def test_train_opens_the_splits_at_the_model_view_size_and_seed(small_dataset, tmp_path):
    from learning.checkpoint import load_checkpoint
    from toolsynth.cli import _open_split, cmd_train

    opened = []

    def open_split(root, split, size, seed):
        opened.append((split, size, seed))
        return _open_split(root, split, size, seed)

    ns = build_parser().parse_args(["train", "--data", str(small_dataset[0]), "--tiny", "--out", str(tmp_path / "run"),
                                    "--variant", "task-unaware", "--seed", "3", "--model-tool-encoder-image-size", "32"])
    assert cmd_train(ns, open_split) == 0
    assert opened == [("train", 32, 3), ("val", 32, 0)]
    ck = load_checkpoint(tmp_path / "run" / "task-unaware" / "best.pt")
    assert ck.seed == 3 and ck.model_config["tool_encoder"]["image_size"] == 32


def test_bad_values_are_named_before_any_work(small_dataset, tmp_path, capsys):
    assert main(["demo", "--checkpoint", str(tmp_path / "typo.pt"), "--out", str(tmp_path / "d")]) == 2
    assert "typo.pt: no such file" in capsys.readouterr().err and not (tmp_path / "d" / "report.md").exists()
    assert main(["demo", "--max-steps", "-5", "--out", str(tmp_path / "d")]) == 2
    assert "--max-steps must be >= 0, got -5" in capsys.readouterr().err
    assert main(["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven.pt"), "--data",
                 str(small_dataset[0] / "test-imagination"), "--device", "gpu", "--out", str(tmp_path / "i")]) == 2
    assert "--device must be auto, cpu, cuda or cuda:N, got 'gpu'" in capsys.readouterr().err
    for flags, said in ((["--threshold", "2"], "--threshold must be in (0, 1], got 2.0"),
                        (["--lr", "0"], "--lr must be positive and finite, got 0.0")):  # before the missing file
        assert main(["imagine", "--checkpoint", str(tmp_path / "typo.pt"), "--data",
                     str(small_dataset[0] / "test-imagination"), *flags, "--out", str(tmp_path / "i")]) == 2
        assert said in capsys.readouterr().err
    assert main(["data", "show", str(small_dataset[0] / "val"), "--out", str(tmp_path / "s.png"),
                 "--per-cell", "0"]) == 2
    assert "--per-cell must be >= 1" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("a file, not a folder")
    for command, said in ((["demo", "--seed", "-1"], "--seed must be an int >= 0, got -1"),
                          (["train", "--data", str(small_dataset[0]), "--tiny", "--lr", "inf"],
                           "--lr must be positive and finite, got inf"),  # the flag's name, not TrainConfig.lr
                          (["train", "--data", str(small_dataset[0]), "--recon-steps", "-1"],
                           "--recon-steps must be an int >= 0, got -1"),
                          (["train", "--data", str(small_dataset[0]), "--model-decoder-bound", "0", "1", "1"],
                           "--model-decoder-bound must be three positive half sizes"),  # a nested config's flag
                          (["train", "--data", str(small_dataset[0]), "--tiny", "--model-tool-encoder-latent", "0"],
                           "--model-decoder-latent (32) must equal --model-tool-encoder-latent (0)"),
                          (["train", "--data", str(small_dataset[0]), "--lambda-laplacian", "-1"],
                           "--lambda-laplacian and --lambda-flatten must be finite and >= 0"),
                          (["harden", "--checkpoint", "td.pt", "--data", str(small_dataset[0]), "--lr", "nan"],
                           "--lr and --imagine-lr must be positive and finite, got nan"),
                          (["refine-decoder", "--checkpoint", "td.pt", "--data", str(small_dataset[0]), "--seed", "-2"],
                           "--seed must be an int >= 0, got -2"),
                          (["validate", "--task", "{}", "--mesh", "m.obj", "--video", str(tmp_path / "v.gif")],
                           "--video " + str(tmp_path / "v.gif") + ": the rollout video is written as MP4"),
                          (["imagine", "--checkpoint", str(CHECKPOINTS / "task-driven.pt"), "--task", "[1, 2]", "--tool", "{}"],
                           "--task must hold a JSON object of the spec's fields, got list"),
                          (["validate", "--data", str(small_dataset[0]), "--split", "val", "--media", str(afile)],
                           f"--media {afile}: exists and is not a directory"),
                          (["validate", "--task", f"{small_dataset[0] / 'val'}:0:x"],
                           "expected SPLIT_DIR:INDEX[:SLOT] with whole numbers")):
        assert main([*command, "--out", str(tmp_path / "out")]) == 2
        assert said in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert main(["data", "build", "--split", "all", "--n", "8", "--library", "30", "--out", str(tmp_path / "ds")]) == 2
    assert "--n 8 with --split all must be a multiple of 40" in capsys.readouterr().err  # before train is built
    assert main(["data", "build", "--split", "val", "--n", "8", "--library", "30", "--out", str(tmp_path / "ds")]) == 2
    assert "--n 8 must be a multiple of 10 for split val" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_imagine_reads_grey_rgb_and_rgba_images_alike(tmp_path):
    import imageio.v3 as iio

    from sim.errors import SpecError
    from toolsynth.imagine import read_image

    grey = np.arange(128 * 128, dtype=np.uint32).reshape(128, 128).astype(np.uint8)
    forms = {"L": grey, "LA": np.stack([grey, np.full_like(grey, 255)], -1), "RGB": np.repeat(grey[..., None], 3, -1),
             "RGBA": np.concatenate([np.repeat(grey[..., None], 3, -1), np.full_like(grey, 255)[..., None]], -1)}
    for name, pixels in forms.items():
        iio.imwrite(tmp_path / f"{name}.png", pixels)
        got = read_image(tmp_path / f"{name}.png", "--tool-image")
        assert got.shape == (128, 128, 3) and (got == grey[..., None]).all(), name
    iio.imwrite(tmp_path / "wide.png", np.zeros((128, 256, 3), np.uint8))
    with pytest.raises(SpecError, match=r"--tool-image .*wide.png: expected a square 8-bit grey, RGB or RGBA image"):
        read_image(tmp_path / "wide.png", "--tool-image")


def _busy(seconds: float) -> None:
    """Python bytecode for ``seconds``, so a pending signal handler runs inside it."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def test_ctrl_c_inside_an_import_that_catches_base_exception_still_stops(interruptible, tmp_path, monkeypatch):
    # as trimesh imports its optional parts: a KeyboardInterrupt raised there was swallowed
    (tmp_path / "swallowing_module.py").write_text(
        "import signal\n"
        "from tests.test_cli import _busy\n"
        "try:\n"
        "    signal.raise_signal(signal.SIGINT)\n"
        "    _busy(0.2)\n"
        "except BaseException:\n"
        "    pass\n"
        "FINISHED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with reliable_interrupts(), pytest.raises(KeyboardInterrupt):
        import swallowing_module

        assert swallowing_module.FINISHED  # the import ran to its end
        _busy(2.0)  # the interrupt arrives here, after the import


def test_ctrl_c_dropped_in_a_weakref_callback_still_stops(interruptible):
    import signal
    import weakref

    class Target:
        pass

    def callback(_):  # Python only prints a KeyboardInterrupt raised here ("Exception ignored in")
        signal.raise_signal(signal.SIGINT)
        _busy(0.05)

    target = Target()
    ref = weakref.ref(target, callback)
    with reliable_interrupts(), pytest.raises(KeyboardInterrupt):
        del target
        _busy(2.0)
    assert ref() is None
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored on the way out


def test_an_ignored_ctrl_c_stays_ignored():
    import signal

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a job a script starts in the background
    try:
        with reliable_interrupts():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
            _busy(0.1)  # nothing raised
    finally:
        signal.signal(signal.SIGINT, previous)
