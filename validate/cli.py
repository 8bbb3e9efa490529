"""toolsynth validate: one tool, a batch over a dataset split, or imagined tools, tried with the JACO arm.

    toolsynth validate --mesh FILE --task SPEC [--pose POSE] [--video V.mp4] [--out V.json]
    toolsynth validate --task SPLIT_DIR:INDEX [--mesh FILE] ...       a dataset task (and its tool)
    toolsynth validate --data DIR --split SPLIT --n N --workers W --out OUT_DIR
    toolsynth validate --imagined EVAL_DIR [--methods M1 M2] --workers W --out OUT_DIR

The three forms are mutually exclusive; the last validates the 2D-feasible imagined tools that
``toolsynth eval`` exported (``validate.imagined``). The flags are generated from ``ValidateArgs``'s fields
(``toolsynth.cliutil``, as every subcommand's), so the console script can mount ``build_parser`` on its
``validate`` subparser and call ``cli_run`` with the parsed namespace (or ``cli_main`` with argv).
Exit status: single tool: 0 when the button was pressed, 1 for any other verdict; batch and
imagined: 0 when the report was written; 2 when the input could not be used.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from sim.dataset.store import json_safe, write_json
from sim.specs import Pose, TaskSpec
from toolsynth.cliutil import (
    add_dataclass_args,
    check_out,
    dataclass_from_args,
    lock_out,
    out_locks,
    spec_from_json,
)
from validate.errors import ConfigError, ValidateError

if TYPE_CHECKING:
    from validate.api import ValidateConfig

SINGLE = ("mesh", "task", "pose", "video")
BATCH = ("data", "split", "n", "types", "examples", "videos_per_category", "notes")
IMAGINED = ("imagined", "methods", "per_type")
#: The report folder of each form without --out.
DEFAULT_OUT = {"batch": "crosscheck", "imagined": "imagined"}
#: Fields of both the batch and the imagined form.
POOL = ("workers", "media")


@dataclass(frozen=True)
class ValidateArgs:
    """Arguments of ``toolsynth validate`` (single-tool, batch and imagined fields, shared fields)."""

    mesh: str | None = field(default=None, metadata={
        "help": "[single] tool mesh file (OBJ/STL/PLY), tool frame, metres; optional with --task SPLIT_DIR:INDEX"})
    task: str | None = field(default=None, metadata={
        "help": "[single] TaskSpec as a JSON file or inline JSON, or SPLIT_DIR:INDEX[:SLOT] for a dataset task "
                "and its tool"})
    pose: str | None = field(default=None, metadata={
        "help": "[single] Pose as a JSON file or inline JSON (e.g. the 2D check's proving pose); omitted: the "
                "dataset's proving pose for SPLIT_DIR:INDEX with the dataset's tool (no --mesh), else a search"})
    video: str | None = field(default=None, metadata={"help": "[single] write the rollout video (MP4) here"})
    data: str | None = field(default=None, metadata={"help": "[batch] dataset root (or a split folder)"})
    split: str | None = field(default=None, metadata={"help": "[batch] split name under --data, e.g. val"})
    n: int | None = field(default=None, metadata={
        "help": "[batch] pairs, spread over the type x 2D label cells as evenly as N allows (exactly for a "
                "multiple of twice the types; default 100)"})
    workers: int | None = field(default=None, metadata={"help": "[batch, imagined] worker processes (default 1)"})
    types: str | None = field(default=None, metadata={"help": "[batch] scenario types (default ABCDE)"})
    media: str | None = field(default=None, metadata={
        "help": "[batch] folder of disagreements/ and examples/ (default --out); [imagined] folder of the "
                "example videos (default OUT/imagined)"})
    examples: int | None = field(default=None, metadata={"help": "[batch] agreeing example videos (default 3)"})
    videos_per_category: int | None = field(default=None, metadata={
        "help": "[batch] disagreement videos per category (default 5); every case gets its JSON"})
    notes: str | None = field(default=None, metadata={"help": "[batch] Markdown file appended to crosscheck.md"})
    imagined: str | None = field(default=None, metadata={
        "help": "[imagined] a toolsynth eval output folder (or its meshes/ folder): validate its 2D-feasible "
                "imagined tools from their 2D poses; writes imagined_sim.json and imagined_sim.md"})
    methods: tuple[str, ...] | None = field(default=None, metadata={
        "help": "[imagined] methods (folders under meshes/), space- or comma-separated, e.g. task-driven "
                "task-unaware; default all"})
    per_type: int | None = field(default=None, metadata={
        "help": "[imagined] validate at most this many 2D-feasible tools per method x type (first in index "
                "order); default all"})
    out: str | None = field(default=None, metadata={
        "help": "single: write the verdict JSON here; batch: the report folder (default crosscheck); imagined: "
                "the report folder (default imagined)"})
    cache_dir: str | None = field(default=None, metadata={
        "help": "CoACD hull cache folder (default: $TOOLSYNTH_CACHE/coacd, else ~/.cache/toolsynth/coacd)"})
    attempts: int = field(default=3, metadata={"help": "poses tried (the given one first, then the best-ranked)"})
    given_only: bool = field(default=False, metadata={
        "help": "try only the given pose (without it: after it fails, also the best-ranked poses of the 2D set)"})
    quiet: bool = field(default=False, metadata={"help": "no progress bar"})

    @property
    def form(self) -> str:
        """``"single"``, ``"batch"`` or ``"imagined"``; raises ``ConfigError`` when forms are mixed or incomplete."""
        given = {name: [f for f in fields if getattr(self, f) is not None]
                 for name, fields in (("single", SINGLE), ("batch", BATCH), ("imagined", IMAGINED), ("pool", POOL))}
        forms = [name for name in ("single", "batch", "imagined") if given[name]]
        if len(forms) > 1:
            got = " and ".join(_flags(given[f]) for f in forms)
            raise ConfigError(f"give one of the single-tool form (--mesh FILE --task SPEC), the batch form (--data DIR "
                              f"--split SPLIT) or the imagined form (--imagined DIR), not {'both' if len(forms) == 2 else 'all three'}; "
                              f"got {got}")
        if forms == ["single"] and given["pool"]:
            raise ConfigError(f"{_flags(given['pool'])}: only for the batch form (--data DIR) or the imagined form "
                              f"(--imagined DIR), not to the single-tool form")
        if forms == ["imagined"]:
            if self.imagined is None:
                raise ConfigError(f"the imagined form needs --imagined DIR (got {_flags(given['imagined'])} without it)")
            return "imagined"
        if forms == ["batch"] or given["pool"]:
            if self.data is None:
                raise ConfigError(f"the batch form needs --data DIR (got {_flags(given['batch'] + given['pool'])} "
                                  f"without it; or give --imagined DIR)")
            return "batch"
        if self.task is None:
            raise ConfigError("give --mesh FILE --task SPEC for one tool, --task SPLIT_DIR:INDEX for a dataset "
                              "task, --data DIR --split SPLIT for a batch, or --imagined DIR for an evaluation's "
                              "imagined tools")
        return "single"

    def methods_tuple(self) -> tuple[str, ...] | None:
        """``--methods``, its values also split at commas (None when not given); raises ``ConfigError``
        when it names none."""
        if self.methods is None:
            return None
        methods = (self.methods,) if isinstance(self.methods, str) else self.methods
        names = tuple(m.strip() for value in methods for m in value.split(",") if m.strip())
        if not names:
            raise ConfigError(f"--methods must name at least one method, got {self.methods!r}")
        return names

    def config(self) -> ValidateConfig:
        from validate.api import ValidateConfig
        from validate.hulls import DEFAULT_CACHE, HullConfig
        from validate.poses import PoseSearchConfig

        return ValidateConfig(hulls=HullConfig(cache_dir=self.cache_dir or str(DEFAULT_CACHE)),
                              search=PoseSearchConfig(attempts=self.attempts, retry_given_pose=not self.given_only))


def _flags(names: list[str]) -> str:
    return ", ".join("--" + n.replace("_", "-") for n in names)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Adds one flag per ``ValidateArgs`` field to ``parser`` (a new one if None)."""
    parser = parser or argparse.ArgumentParser(prog="toolsynth validate")
    if parser.description is None:  # the three forms, as in this module's docstring
        parser.description = "\n".join(__doc__.splitlines()[:7])
        parser.epilog = __doc__[__doc__.index("Exit status"):].strip()
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    add_dataclass_args(parser, ValidateArgs)
    return parser


def cli_main(argv: list[str] | None = None) -> int:
    """Runs ``toolsynth validate`` from ``argv``; returns the exit status."""
    return cli_run(build_parser().parse_args(argv), argv)


def cli_run(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    """Runs ``toolsynth validate`` from a parsed namespace (extra attributes, e.g. a subcommand's, are ignored)."""
    args = dataclass_from_args(ValidateArgs, ns)
    with out_locks():  # the batch and imagined forms lock their report folder
        try:
            form = args.form
            if args.out:  # before any rollout: the single-tool form writes one JSON file, the others a folder
                check_out(Path(args.out), "file" if form == "single" else "dir")
            if form != "single":
                lock_out(Path(args.out or DEFAULT_OUT[form]), f"toolsynth validate ({form})")
            for flag, folder in (("--media", args.media), ("--cache-dir", args.cache_dir)):
                if folder is not None:  # not found unwritable only when the first video or hull is written
                    check_out(Path(folder), "dir", flag)
            if args.video:
                if Path(args.video).suffix.lower() != ".mp4":
                    raise ConfigError(f"--video {args.video}: the rollout video is written as MP4; give a path ending in .mp4")
                check_out(Path(args.video), "file", "--video")
            if form == "batch":
                return _run_batch(args, argv)
            if form == "imagined":
                return _run_imagined(args, argv)
            verdict = _run_single(args)
        except BrokenPipeError:  # stdout piped into a reader that stopped: toolsynth.cli.main's to answer
            raise
        except (ValidateError, ValueError, OSError) as exc:  # SpecError, OutPathError: ValueErrors; DatasetError: OSError
            print(f"error: {exc}", file=sys.stderr)  # as every other subcommand
            return 2
    record = json_safe(verdict.to_dict())
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        write_json(args.out, record, sort_keys=True)
    print(json.dumps(record, indent=2, sort_keys=True))
    print(f"robot check: {verdict.reason}" + ("" if verdict.success else f" ({verdict.detail})")
          + (f"; rollout video {verdict.video}" if verdict.video else ""), file=sys.stderr)  # stdout stays JSON
    return 0 if verdict.success else 1


def _run_single(args: ValidateArgs):
    from validate.errors import MeshError

    try:
        return _run_one(args)
    except MeshError as exc:  # said with the file, where the mesh came from one
        if args.mesh is None or str(args.mesh) in str(exc):
            raise
        raise MeshError(f"--mesh {args.mesh}: {exc}") from None


def _run_one(args: ValidateArgs):
    from validate.api import run_tool
    from validate.dataset import open_split, pair_at, parse_task_ref

    ref = parse_task_ref(args.task)
    pose = None if args.pose is None else spec_from_json(Pose, args.pose, "--pose", ConfigError)
    if ref is not None:
        reader = open_split(ref[0])
        pair = pair_at(reader, ref[1], ref[2])
        item = pair.item()
        if args.mesh is None:
            return run_tool(pair.task, item.mesh, pose or pair.pose, args.config(), video=args.video,
                            footprint=item.footprint)
        return run_tool(pair.task, args.mesh, pose, args.config(), video=args.video)
    if args.mesh is None:
        raise ConfigError("--mesh FILE is required unless --task names a dataset task (SPLIT_DIR:INDEX); got "
                          f"--task {args.task[:60]!r}")
    task = spec_from_json(TaskSpec, args.task, "--task", ConfigError, " or SPLIT_DIR:INDEX")
    return run_tool(task, args.mesh, pose, args.config(), video=args.video)


def _run_batch(args: ValidateArgs, argv: list[str] | None) -> int:
    from validate.crossrun import DatasetRun, run_dataset

    given = {k: getattr(args, k) for k in BATCH + POOL if getattr(args, k) is not None}
    run = DatasetRun(**given, out=args.out or DEFAULT_OUT["batch"])
    summary = run_dataset(run, args.config(), progress=not args.quiet, command=_command(argv))
    t = summary["types"]["all"]
    print(f"{t['pairs']} pairs, {t['errors']} errors: agreement {100 * t['agreement']:.1f}% "
          f"(2D+sim+ {t['both']}, 2D+sim- {t['only_2d']}, 2D-sim+ {t['only_sim']}, 2D-sim- {t['neither']}); "
          f"report in {os.path.join(run.out, 'crosscheck.md')}")
    return 0


def _run_imagined(args: ValidateArgs, argv: list[str] | None) -> int:
    from validate.imagined import ImaginedRun, run_imagined

    run = ImaginedRun(args.imagined, out=args.out or DEFAULT_OUT["imagined"], workers=1 if args.workers is None else args.workers,
                      methods=args.methods_tuple(), media=args.media, per_type=args.per_type)
    summary = run_imagined(run, args.config(), progress=not args.quiet, command=_command(argv))
    for method, types in summary["methods"].items():
        t = types["all"]
        share = "n/a" if t["share"] is None else f"{100 * t['share']:.1f}%"
        print(f"{method}: {t['sim_success']} of {t['sim_run']} 2D-feasible imagined tools pressed the button in sim "
              f"({share}; {t['errors']} errors; {t['feasible_2d']} 2D-feasible of {t['imagined']} imagined)")
    print(f"report in {os.path.join(run.out, 'imagined_sim.md')}")
    return 0


def _command(argv: list[str] | None) -> str:
    """The command line as typed, for the report."""
    words = list(sys.argv[1:] if argv is None else argv)
    words = words[1:] if words[:1] == ["validate"] else words  # mounted as ``toolsynth validate``
    return "toolsynth validate " + " ".join(words)
