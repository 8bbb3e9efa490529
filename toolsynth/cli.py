"""toolsynth: task-driven 3D tool synthesis (Imagine That!, ICLR 2021) with a MuJoCo robot check.
One command, one subcommand per job:

    toolsynth demo --out DIR                     the main job on shipped defaults
    toolsynth data build --split train --out D   build (or resume) a dataset split (--split all: every one)
    toolsynth data info D                        counts per type x label and the fingerprint
    toolsynth data show D --out sheet.png        contact sheet of examples
    toolsynth train --data D --variant both --out RUN   train the model (paper protocol)
    toolsynth refine-decoder --checkpoint TD.pt --data D --out RUN   sharpen ψ' (extension)
    toolsynth eval --checkpoints TD.pt TU.pt --data D --out DIR   Table 1 and figures
    toolsynth harden --checkpoint TD.pt --data D --out RUN   fine-tune σ on its imagined tools (extension)
    toolsynth ensemble --checkpoint TD.pt --members R4.pt R8.pt --out S.pt   several σ for imagination (extension)
    toolsynth imagine --checkpoint TD.pt --data D/test-imagination --index 0 --out DIR [--robot]
    toolsynth imagine --checkpoint TD.pt --task T.json --tool W.json --out DIR   from specs (see its --help)
    toolsynth imagine --checkpoint TD.pt --task-image T.png --tool-image V.png --tool-silhouette M.png --out DIR
    toolsynth validate --mesh tool.obj --task task.json   try a tool with the JACO arm in MuJoCo
    toolsynth validate --data D --split val --n 1000 --out OUT   2D-vs-sim cross-check
    toolsynth validate --imagined EVAL_OUT --out OUT      robot check of 2D-successful imagined tools
    toolsynth doctor                             check the headless renderer and versions
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path

# Idle OpenMP threads sleep instead of spinning: on a shared 2-core machine spinning threads made
# training steps 5-10x slower. Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from toolsynth.cliutil import (
    OutPathError,
    add_dataclass_args,
    check_out,
    dataclass_from_args,
    lock_out,
    out_locks,
    reliable_interrupts,
)
from toolsynth.version import code_version, library_versions


def cmd_data_build(args: argparse.Namespace) -> int:
    import math

    from sim.dataset.build import BuildConfig, build
    from sim.dataset.splits import SPLITS
    from sim.errors import SpecError

    if args.split == "all" and isinstance(args.n, int) and args.n > 0:
        unit = math.lcm(*(s.unit for s in SPLITS.values()))
        if args.n % unit:
            raise SpecError(f"--n {args.n} with --split all must be a multiple of {unit}, which balances every split "
                            f"exactly ({', '.join(f'{name}: {s.unit}' for name, s in SPLITS.items())})")
    # every split's settings checked before the first is built (--n must suit each of --split all)
    configs = [dataclass_from_args(BuildConfig, argparse.Namespace(**vars(args) | {"split": split}))
               for split in (SPLITS if args.split == "all" else [args.split])]
    for cfg in configs:
        manifest = build(cfg, progress=not args.quiet)
        stats = manifest.pop("build_stats")
        print(f"{cfg.split}: {manifest['n_tasks']} tasks, {manifest['library']} tools, "
              f"{manifest['bytes'] / 1e6:.1f} MB in {cfg.split_dir}")
        print(f"built {stats['units_built']}/{stats['units_total']} shards in {stats['wall_s']:.1f} s "
              f"({stats['images'] / max(stats['wall_s'], 1e-9):.0f} images/s)")
        print(f"fingerprint: {manifest['fingerprint']}")
    return 0


def cmd_data_info(args: argparse.Namespace) -> int:
    import hashlib

    from sim.dataset.reader import SplitReader, find_splits
    from sim.specs import SCENARIO_TYPES

    fps = []
    for d in find_splits(args.dir):
        r = SplitReader(d)
        m = r.manifest
        fp = r.verify() if args.verify else m["fingerprint"]
        fps.append(fp)
        print(f"[{m['split']}] {len(r)} tasks ({m['mode']}, {m['tools_per_task']} tool(s) each), "
              f"library of {m['library']} tools, seed {m['seed']}, samplers v{m['config'].get('sampler_version', 1)}, "
              f"{m['bytes'] / 1e6:.1f} MB, code {m['code_version']}")
        what = "" if m["tools_per_task"] == 1 else " tools"  # test-selection: counted per tool, 3 per task
        print(f"  {'type':<5}{'feasible' + what:>16}{'infeasible' + what:>18}{'tasks':>8}")
        counts = r.counts()
        for t in sorted(counts):
            c = counts[t]
            n_tasks = int((r.scenario == SCENARIO_TYPES.index(t)).sum())
            print(f"  {t:<5}{c[1]:>16}{c[0]:>18}{n_tasks:>8}")
        print(f"  {m['split']} fingerprint: {fp}")
        r.close()
    total = fps[0] if len(fps) == 1 else hashlib.sha256("".join(fps).encode()).hexdigest()
    print(f"fingerprint: {total}")
    return 0


def cmd_data_show(args: argparse.Namespace) -> int:
    from sim.dataset.reader import SplitReader, find_splits
    from sim.dataset.sheet import contact_sheet
    from sim.errors import DatasetError

    dirs = find_splits(args.dir)
    if args.split:
        dirs = [d for d in dirs if d.name == args.split]
        if not dirs:
            raise DatasetError(f"no split {args.split!r} under {args.dir}; it holds "
                               f"{[d.name for d in find_splits(args.dir)]}")
    out = contact_sheet(SplitReader(dirs[0]), args.out, per_cell=args.per_cell)
    print(f"wrote {out}")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    import numpy as np

    from sim.render import TaskRenderer
    from sim.scenarios import sample_task

    backend = os.environ.get("MUJOCO_GL", "")
    print(f"toolsynth {code_version()}")
    for pkg, version in library_versions().items():  # first: most wanted when the render below fails
        print(f"{pkg} {version or 'not installed'}", flush=True)
    img = TaskRenderer().render(sample_task("A", np.random.default_rng(0)))
    print(f"MUJOCO_GL={backend}: rendered a {img.shape[0]}x{img.shape[1]} task image")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    import json

    from toolsynth.demo import DemoConfig, run_demo, summary_text

    cfg = dataclass_from_args(DemoConfig, args)
    check_out(cfg.out, "dir")  # the default --out too
    lock_out(cfg.out, "toolsynth demo")
    report = run_demo(cfg)
    print(summary_text(json.loads(report.with_suffix(".json").read_text())))
    print(f"wrote {report} (and its figures, meshes and videos)")
    return 0


def _open_split(root: Path, split: str, tool_size: int, seed: int = 0):
    from sim.dataset.torch_data import ToolTaskDataset

    return ToolTaskDataset(Path(root) / split, tool_size=tool_size, seed=seed)


def cmd_train(args: argparse.Namespace, open_split=_open_split) -> int:
    """Trains on ``open_split(data, split, view size, seed)``: the training views drawn by
    ``--seed``, the validation views the same for every seed (seed 0), so that runs of
    different seeds are scored on the same pairs."""
    import json

    from learning.config import as_flags
    from learning.errors import LearningError
    from learning.train import train
    from learning.train_config import TrainConfig
    from sim.dataset.store import json_safe

    base = TrainConfig.tiny(args.out or "runs/tiny") if getattr(args, "tiny", False) else TrainConfig()
    try:
        cfg = dataclass_from_args(TrainConfig, args, base)
    except LearningError as exc:
        raise as_flags(exc, TrainConfig) from None
    check_out(cfg.out, "dir")  # the default --out too
    lock_out(cfg.out, "toolsynth train")
    size = cfg.model.view_size
    metrics = train(cfg, open_split(args.data, "train", size, cfg.seed), open_split(args.data, "val", size, 0))
    print(json.dumps(json_safe(metrics), indent=2))
    return 0


def cmd_refine_decoder(args: argparse.Namespace) -> int:
    from learning.checkpoint import load_checkpoint
    from learning.decoder_refine import refine_decoder
    from learning.model_config import ModelConfig
    from learning.refine_config import DecoderRefineConfig

    cfg = dataclass_from_args(DecoderRefineConfig, args)
    size = ModelConfig.from_dict(load_checkpoint(cfg.checkpoint).model_config).view_size
    result = refine_decoder(cfg, _open_split(cfg.data, "train", size), _open_split(cfg.data, "val", size))
    val = result["val"]
    print(f"ψ' of step {result['best_step']} kept: held-out silhouette IoU {val['iou_heldout']:.3f} on "
          f"validation; wrote {', '.join(result['checkpoints'])}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from learning.eval_config import EvalConfig
    from learning.experiments import run_eval

    cfg = dataclass_from_args(EvalConfig, args)
    results = run_eval(cfg)
    print((Path(cfg.out) / "table1.md").read_text())
    resumed = f" (resumed: {', '.join(results['resumed'])} done before)" if results.get("resumed") else ""
    print(f"evaluation took {results['timings']['total_s']:.0f} s{resumed}; wrote {cfg.out}/table1.md, table1.json "
          f"and table1.png")
    return 0


def cmd_harden(args: argparse.Namespace) -> int:
    from learning.harden_config import HardenConfig
    from learning.hardening import harden

    result = harden(dataclass_from_args(HardenConfig, args))
    last = result["rounds"][-1]
    print(f"σ hardened for {last['round']} rounds: validation accuracy on real tools {100 * last['val_acc']:.1f}%; "
          f"wrote {result['checkpoint']}")
    return 0


def cmd_ensemble(args: argparse.Namespace) -> int:
    from learning.ensemble import build_ensemble
    from learning.ensemble_config import EnsembleConfig

    cfg = dataclass_from_args(EnsembleConfig, args)
    path = build_ensemble(cfg.checkpoint, list(cfg.members), cfg.out)
    mb = path.stat().st_size / 1e6
    print(f"wrote {path}: the σ of {cfg.checkpoint} and of {len(cfg.members)} more ({mb:.1f} MB)")
    return 0


def cmd_imagine(args: argparse.Namespace) -> int:
    import json

    from sim.dataset.store import json_safe
    from toolsynth.imagine import ImagineArgs, imagine_one

    cfg = dataclass_from_args(ImagineArgs, args)
    summary = imagine_one(cfg)
    v = summary["verdict"]
    checked = {} if summary["verified_on_the_way"] is None else {"verified_on_the_way": summary["verified_on_the_way"]}
    print(json.dumps(json_safe({k: summary[k] for k in ("steps", "sigma", "sigma_reached")} | checked
                               | {"feasible": v["feasible"], "reason": v["reason"],
                                  "warm_start_feasible": summary["warm_start_verdict"]["feasible"]}), indent=2))
    if summary["warm_start_verdict"]["feasible"]:
        read_off = " on the task geometry read off --task-image" if cfg.task_image is not None else ""
        print(f"the warm start as ψ' decodes it (warm_start.obj) passes the 2D check{read_off}: imagination had "
              "a feasible tool to begin with (test-imagination's tools fail as they are)")
    pose = ", pose.json" if v["feasible"] else ""
    tool = ", tool.json" if cfg.tool_image is None else ""  # the warm start as a spec, unless it came as images
    print(f"wrote {cfg.out}/: evolution.png, evolution.mp4, sigma.png, imagined.obj, warm_start.obj, verdict.json, "
          f"task.json{tool}{pose}, inputs/")
    if "robot" in summary:
        r = summary["robot"]
        print(f"robot check: {'success' if r['success'] else 'failure'} ({r['reason']}: {r['detail']}); "
              f"wrote robot.json{', robot.mp4' if r['video'] else ''}")
    elif cfg.robot:
        print("robot check: skipped, the 2D check rejects the imagined tool")
    elif v["feasible"]:
        print(f"robot check: toolsynth validate --mesh {cfg.out}/imagined.obj --task {cfg.out}/task.json "
              f"--pose {cfg.out}/pose.json (or imagine with --robot)")
    return 0


class _Version(argparse.Action):
    """``--version``: the code version recorded with datasets and checkpoints (read only when asked)."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"toolsynth {code_version()}")
        parser.exit()


def _add_demo(p: argparse.ArgumentParser) -> None:
    from toolsynth.demo import DemoConfig

    add_dataclass_args(p, DemoConfig)
    p.set_defaults(func=cmd_demo)


def _add_data(p: argparse.ArgumentParser) -> None:
    from sim.dataset.build import BuildConfig
    from sim.dataset.splits import SPLITS

    dsub = p.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    b = dsub.add_parser("build", help="build or resume one split (atomic shards, worker processes)", description=(
        "Build (or resume) a dataset split into --out/<split>: tools-NNNN.h5 (the rendered tool library), "
        "tasks-NNNN.h5 (tasks, labels, proving poses, task images), build.json (the settings) and, once every "
        "shard is written, manifest.json. Shards are written atomically; re-run the same command to resume."))
    add_dataclass_args(b, BuildConfig, choices={"split": [*SPLITS, "all"]})
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_data_build)
    i = dsub.add_parser("info", help="counts per type x label and the content fingerprint")
    i.add_argument("dir", type=Path, help="dataset root or split directory")
    i.add_argument("--verify", action=argparse.BooleanOptionalAction, default=True,
                   help="recompute every shard digest from its content (default: on)")
    i.set_defaults(func=cmd_data_info)
    s = dsub.add_parser("show", help="contact sheet: feasible and infeasible examples per type")
    s.add_argument("dir", type=Path, help="dataset root or split directory")
    s.add_argument("--out", type=Path, required=True, help="PNG file to write")
    s.add_argument("--split", default=None, help="which split under a root (default: the first found)")
    s.add_argument("--per-cell", type=int, default=2, help="examples per type and label (default: 2)")
    s.set_defaults(func=cmd_data_show, out_kind="file")


def _add_train(p: argparse.ArgumentParser) -> None:
    from learning.train_config import TrainConfig

    p.add_argument("--data", type=Path, required=True, help="dataset directory (train and val splits)")
    p.add_argument("--tiny", action="store_true", help="start from TrainConfig.tiny (smoke runs, tests): its small "
                   "model (latent 32) and few steps (20 reconstruction, 10 predictor, batch 4) replace the paper's "
                   "defaults shown here, and other flags change those")
    add_dataclass_args(p, TrainConfig, base=TrainConfig())
    p.set_defaults(func=cmd_train)


def _add_refine_decoder(p: argparse.ArgumentParser) -> None:
    from learning.refine_config import DecoderRefineConfig

    add_dataclass_args(p, DecoderRefineConfig)
    p.set_defaults(func=cmd_refine_decoder)


def _add_eval(p: argparse.ArgumentParser) -> None:
    from learning.eval_config import IMAGINATION_METHODS, IMAGINATION_SPLITS, EvalConfig
    from learning.imagine_config import LATENT_SPACES, OPTIMIZERS, RANDOM_WALK_SCALES

    add_dataclass_args(p, EvalConfig, choices={"methods": list(IMAGINATION_METHODS), "optimizer": list(OPTIMIZERS),
                                               "latent_space": list(LATENT_SPACES),
                                               "imagination_split": list(IMAGINATION_SPLITS),
                                               "random_walk_scale": list(RANDOM_WALK_SCALES)})
    p.set_defaults(func=cmd_eval)


def _add_harden(p: argparse.ArgumentParser) -> None:
    from learning.harden_config import HardenConfig
    from learning.imagine_config import LATENT_SPACES

    add_dataclass_args(p, HardenConfig, choices={"latent_space": list(LATENT_SPACES)})
    p.set_defaults(func=cmd_harden)


def _add_ensemble(p: argparse.ArgumentParser) -> None:
    from learning.ensemble_config import EnsembleConfig

    add_dataclass_args(p, EnsembleConfig)
    p.set_defaults(func=cmd_ensemble, out_kind="file")


def _add_imagine(p: argparse.ArgumentParser) -> None:
    from learning.imagine_config import METHODS, OPTIMIZERS, RANDOM_WALK_SCALES
    from toolsynth.imagine import ImagineArgs

    add_dataclass_args(p, ImagineArgs, choices={"method": list(METHODS), "optimizer": list(OPTIMIZERS),
                                                "random_walk_scale": list(RANDOM_WALK_SCALES)})
    p.set_defaults(func=cmd_imagine)


def _add_validate(p: argparse.ArgumentParser) -> None:
    import validate

    validate.build_parser(p)
    p.set_defaults(func=None)


def _add_doctor(p: argparse.ArgumentParser) -> None:
    p.set_defaults(func=cmd_doctor)


# name: (one-line help, description or None, adds the arguments: imports only that command's modules)
#: The project's packages, whose loggers say at INFO what a command does (``main``).
PACKAGES = ("toolsynth", "sim", "models", "learning", "validate")

_COMMANDS: dict[str, tuple[str, str | None, Callable[[argparse.ArgumentParser], None]]] = {
    "demo": ("one task per type: the 2D check, imagination with videos, the robot check", (
        "One task of each type A-E with the shipped checkpoints, no dataset needed: a toolkit of five tools judged "
        "by the paper's 2D check, a tool imagined from each task's first infeasible one (hardened σ by default), "
        "and the JACO arm in MuJoCo trying the feasible tools. Writes into --out: report.md and report.json, "
        "verdicts.png, tool_views.png, evolution.png, sigma.png, evolution_<type>.mp4, imagined_<type>.obj, "
        "validate/ (rollout videos) and robot_check.png."), _add_demo),
    "data": ("build, inspect and draw datasets", (
        "Datasets: build (or resume) a split, print its counts and fingerprint, or draw a contact sheet of its "
        "examples; each ACTION has its own --help."), _add_data),
    "train": ("train ψ, ψ', φ and σ with the paper's curriculum", (
        "The paper's curriculum (appendix B): the reconstruction stage (ψ, ψ'), then the predictor stage of each "
        "variant. Writes into --out: config.json, metrics.json, tensorboard/ and a folder per stage (recon/, "
        "task-driven/, task-unaware/) with latest.pt (resumable) and final.pt, and in each variant's folder best.pt "
        "(the lowest validation task loss) and model.pt (best.pt in half precision, for shipping). Re-run the same "
        "command to resume."),
        _add_train),
    "refine-decoder": ("extension: train ψ' further, alone, at a sharper rasterizer blur", (
        "An extension: train the mesh decoder ψ' of a checkpoint on alone, with the soft rasterizer's blur σ "
        "(--sigma-px2, px², not the success predictor σ) sharper than the curriculum's. Writes into --out: "
        "latest.pt (resumable), best.pt, refine.json and model.pt; --also writes copies of other checkpoints of "
        "the same ψ with this ψ' put in."), _add_refine_decoder),
    "eval": ("tool selection and tool imagination: Table 1, figures, meshes", (
        "The paper's two experiments on the test splits: tool selection and tool imagination (task-driven, "
        "task-unaware, random walk, oracle). Writes into --out: table1.md and table1.json (per type and total, "
        "mean ± 95% interval, and the methods compared instance by instance), table1.png (those rates as bars "
        "beside the paper's), evolution_<method>.png, "
        "sigma_<method>.png and meshes/<method>/<index>_<type>.obj with a JSON sidecar (task, 2D verdict, σ)."),
        _add_eval),
    "harden": ("extension: fine-tune σ on its own imagined tools, judged by the 2D check", (
        "An extension: rounds of imagining tools for infeasible training tasks, judging every decoded latent with "
        "the 2D check, and fine-tuning σ alone on those labels and the dataset's own pairs. Writes into --out: "
        "round<k>.pt after every round, state.pt (resumable), history.json and hardened.pt (the last round in "
        "half precision). Re-run the same command, with more --rounds if wanted, to resume."), _add_harden),
    "ensemble": ("extension: one file of several σ that imagination must all convince", (
        "An extension: write the σ of --members (hardening rounds of --checkpoint) into one file for --sigmas of "
        "eval, imagine and demo; imagination then follows the least convinced σ and stops when all reach γ."),
        _add_ensemble),
    "imagine": ("imagine a tool for one task from one warm-start tool", (
        "Imagine a tool for one task from one warm-start tool, taken from a dataset, from specs or from images. "
        "Writes into --out: evolution.png and evolution.mp4 (the tool as imagination changes it), sigma.png, "
        "imagined.obj, warm_start.obj, verdict.json, task.json and tool.json (the warm start, unless it came as "
        "images: --task and --tool repeat the run), pose.json (when the 2D check accepts the tool), "
        "inputs/ (the model's input images) and, with --robot and a tool the 2D check accepts, robot.json and "
        "robot.mp4 (the JACO arm's verdict and rollout). Exit status 0 once these are written, whatever the "
        "verdict (verdict.json gives it), 2 when the input cannot be used."), _add_imagine),
    "validate": ("try tools with the JACO arm in MuJoCo (coacd hulls, mink IK)", None, _add_validate),
    "doctor": ("check the headless GL backend and library versions", (
        "Render one task image with the GL backend MUJOCO_GL names (egl, osmesa or glfw; when unset, egl and then "
        "osmesa are probed) "
        "and print the versions of the libraries that matter."), _add_doctor),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The console script's parser; ``only`` names the one subcommand whose arguments (and modules) are
    loaded, "" none (``toolsynth --help``), None every one."""
    p = argparse.ArgumentParser(prog="toolsynth", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging (of the project's own modules)")
    p.add_argument("--version", action=_Version, help="print the code version (package version + git commit)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_line, description, add_arguments) in _COMMANDS.items():
        sp = sub.add_parser(name, help=help_line, description=description)
        if only is None or only == name:
            add_arguments(sp)
    return p


def _errors() -> tuple[type[BaseException], ...]:
    from learning.errors import LearningError
    from models.errors import ModelError
    from sim.errors import SimError
    from validate.errors import ValidateError

    return (SimError, ModelError, LearningError, ValidateError, OutPathError)


#: The commands that resume where a stopped run of the same command left off (and ``data build``).
RESUMING = frozenset({"train", "eval", "harden", "refine-decoder"})


def stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (``| head`` after its lines): poll says POLLERR."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll here, or no real stdout (a test's capture)
        return False


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # The top-level options take no values, so the first other word names the subcommand. Parsing
    # loads settings only, no mujoco: --help and --version end here without probing a GL backend.
    try:
        from sim import gl
        from sim.errors import RenderError

        args = build_parser(only=next((a for a in argv if not a.startswith("-")), "")).parse_args(argv)
        gl.configure(strict=False)  # before anything imports mujoco; renders fail later with the reason
    except KeyboardInterrupt:  # before the command began (first: RenderError may not be imported yet)
        print("interrupted", file=sys.stderr)
        return 130
    except RenderError as exc:  # a MUJOCO_GL that mujoco's import would refuse
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # force: dm_control configures the root logger on import, which would silence ours. Our packages
    # say what they do at INFO (-v: DEBUG); the libraries beneath them (PyOpenGL, dm_control's absl,
    # matplotlib) only warn, -v or not.
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s", force=True)
    for package in PACKAGES:
        logging.getLogger(package).setLevel(logging.DEBUG if args.verbose else logging.INFO)
    with out_locks(), reliable_interrupts():
        try:
            if args.command == "validate":  # its own parser and errors (validate.cli)
                import validate

                return validate.cli_main(argv[argv.index("validate") + 1:])
            if getattr(args, "out", None) is not None:
                kind = getattr(args, "out_kind", "dir")
                check_out(args.out, kind)
                if kind == "dir":
                    lock_out(args.out, " ".join(["toolsynth", args.command, getattr(args, "data_command", None) or ""])
                             .strip())
            data = getattr(args, "data", None)
            if data is not None and not Path(data).is_dir():  # said with its flag, before any work
                from sim.errors import DatasetError

                raise DatasetError(f"--data {data}: {'not a directory' if Path(data).exists() else 'no such directory'}")
            return int(args.func(args) or 0)
        except _errors() as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            resumes = args.command in RESUMING or getattr(args, "data_command", None) == "build"
            print("interrupted" + ("; re-run the same command to resume" if resumes else ""), file=sys.stderr)
            return 130
        except BrokenPipeError:
            if not stdout_closed():  # another pipe broke (a worker's): a real error
                raise
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
            return 128 + 13  # as a shell reports a command SIGPIPE ended

if __name__ == "__main__":
    sys.exit(main())
