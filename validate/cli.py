"""Command-line entry for one tool: ``toolsynth validate --mesh FILE --task SPEC_JSON [--pose POSE_JSON] ...``.

The flags are generated from ``ValidateArgs``'s fields (name, type, default, help), so the console
script can mount ``build_parser`` or call ``cli_main`` as its ``validate`` subcommand. Exit status:
0 when the button was pressed, 1 for any other verdict, 2 when the input could not be used.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import typing
from dataclasses import dataclass, field
from typing import Any

from sim.specs import Pose, TaskSpec
from validate.api import ValidateConfig, run_tool
from validate.errors import ConfigError, ValidateError
from validate.hulls import DEFAULT_CACHE, HullConfig
from validate.poses import PoseSearchConfig


@dataclass(frozen=True)
class ValidateArgs:
    """Arguments of ``toolsynth validate`` for one tool."""

    mesh: str = field(metadata={"help": "tool mesh file (OBJ/STL/PLY), tool frame, metres"})
    task: str = field(metadata={"help": "TaskSpec as a JSON file or an inline JSON object"})
    pose: str | None = field(default=None, metadata={
        "help": "Pose as a JSON file or inline JSON (e.g. the 2D check's proving pose); omitted: search"})
    video: str | None = field(default=None, metadata={"help": "write the rollout video (MP4) here"})
    out: str | None = field(default=None, metadata={"help": "write the verdict as JSON here"})
    cache_dir: str = field(default=str(DEFAULT_CACHE), metadata={"help": "CoACD hull cache folder"})
    attempts: int = field(default=3, metadata={"help": "poses tried when none is given"})
    retry: bool = field(default=False, metadata={"help": "after the given pose fails, try ranked poses too"})

    def config(self) -> ValidateConfig:
        return ValidateConfig(hulls=HullConfig(cache_dir=self.cache_dir),
                              search=PoseSearchConfig(attempts=self.attempts, retry_given_pose=self.retry))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Adds one flag per ``ValidateArgs`` field to ``parser`` (a new one if None)."""
    parser = parser or argparse.ArgumentParser(prog="toolsynth validate", description=__doc__.splitlines()[0])
    hints = typing.get_type_hints(ValidateArgs)
    for f in dataclasses.fields(ValidateArgs):
        flag = "--" + f.name.replace("_", "-")
        help_text = f.metadata.get("help", "")
        required = f.default is dataclasses.MISSING
        if hints[f.name] is bool:
            parser.add_argument(flag, dest=f.name, action="store_true", help=help_text)
            continue
        kind = int if hints[f.name] is int else str
        parser.add_argument(flag, dest=f.name, type=kind, required=required,
                            default=None if required else f.default, help=help_text)
    return parser


def cli_main(argv: list[str] | None = None) -> int:
    """Runs ``toolsynth validate`` for one tool; prints the verdict as JSON; returns the exit status."""
    ns = build_parser().parse_args(argv)
    args = ValidateArgs(**vars(ns))
    try:
        task = TaskSpec.from_dict(_json_arg(args.task, "--task"))
        pose = None if args.pose is None else Pose.from_dict(_json_arg(args.pose, "--pose"))
        verdict = run_tool(task, args.mesh, pose, args.config(), video=args.video)
    except (ValidateError, ValueError) as exc:  # SpecError is a ValueError
        print(f"toolsynth validate: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(verdict.to_dict(), indent=2, sort_keys=True)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    print(text)
    return 0 if verdict.success else 1


def _json_arg(value: str, flag: str) -> dict[str, Any]:
    """A JSON object from a file path or an inline string."""
    try:
        if os.path.isfile(value):
            with open(value) as fh:
                data = json.load(fh)
        else:
            data = json.loads(value)
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{flag} must be a JSON file or an inline JSON object, got {value!r}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{flag} must hold a JSON object, got {type(data).__name__}")
    return data
