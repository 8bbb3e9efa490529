"""Smoke tests of the console script's subcommands."""

import json

import pytest

from toolsynth.cli import build_parser, main


def test_demo_writes_a_report(tmp_path):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    report = (tmp_path / "demo" / "report.md").read_text()
    assert "verdicts.png" in report
    assert (tmp_path / "demo" / "verdicts.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert [t["scenario"] for t in summary["tasks"]] == list("ABCDE")
    for row in summary["verdicts"]:  # every demo task separates the toolkit
        assert 0 < sum(v["feasible"] for v in row) < len(row)


def test_demo_into_an_unwritable_place(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["demo", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = capsys.readouterr().out
    for cmd in ("demo", "data", "doctor"):
        assert cmd in out


def test_doctor(capsys):
    assert main(["doctor"]) == 0
    assert "rendered" in capsys.readouterr().out
