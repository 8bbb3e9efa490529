"""Robot-in-the-loop validation (DESIGN §7): a tool mesh is decomposed into CoACD hulls, held by the
Kinova JACO of dm_control behind the boundary, planned with mink IK and must physically press the
button in a MuJoCo rollout.

Public API::

    from validate import run_tool, run_batch, BatchItem, ValidateConfig, SimVerdict
    verdict = run_tool(task, "tool.obj", pose)      # pose: e.g. sim.feasibility.check(...).pose
    results = run_batch(items, workers=2)           # errors become "error" verdicts
    write_report([CrossRow(key, type, feasible_2d, verdict), ...], "docs/results")
    run_dataset(DatasetRun(data="data", split="val", n=1000, out="docs/results"))   # the cross-check
    demo_validate([(task, mesh, pose), ...], "out/validate")    # the demo: verdicts + rollout videos
    run_imagined(ImaginedRun("docs/results/eval", out="docs/results"))   # imagined tools in sim, per method x type

CLI: mount ``build_parser(subparser)`` and call ``cli_run(namespace)`` (or ``cli_main(argv)``).

The names below are imported on first use, so that importing one light module of the package
(as the command line does for its flags) does not import the rest.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolsynth.lazy import lazy_exports

if TYPE_CHECKING:
    from validate.api import ValidateConfig, run_tool
    from validate.batch import BatchItem, BatchResult, run_batch, validate_item
    from validate.cli import ValidateArgs, build_parser, cli_main, cli_run
    from validate.crosscheck import CrossRow, summarize, write_report
    from validate.crossrun import DatasetRun, run_dataset
    from validate.dataset import Pair, select_pairs
    from validate.demo import demo_validate
    from validate.errors import ConfigError, MeshError, SceneError, ValidateError
    from validate.imagined import ImaginedRun, run_imagined
    from validate.verdict import REASONS, SimVerdict

_MODULES = {  # module: the names it exports
    "validate.api": ("ValidateConfig", "run_tool"),
    "validate.batch": ("BatchItem", "BatchResult", "run_batch", "validate_item"),
    "validate.cli": ("ValidateArgs", "build_parser", "cli_main", "cli_run"),
    "validate.crosscheck": ("CrossRow", "summarize", "write_report"),
    "validate.crossrun": ("DatasetRun", "run_dataset"),
    "validate.dataset": ("Pair", "select_pairs"),
    "validate.demo": ("demo_validate",),
    "validate.errors": ("ConfigError", "MeshError", "SceneError", "ValidateError"),
    "validate.imagined": ("ImaginedRun", "run_imagined"),
    "validate.verdict": ("REASONS", "SimVerdict"),
}
__all__ = [
    "REASONS", "BatchItem", "BatchResult", "ConfigError", "CrossRow", "DatasetRun", "ImaginedRun", "MeshError", "Pair", "SceneError",
    "SimVerdict", "ValidateArgs", "ValidateConfig", "ValidateError", "build_parser", "cli_main", "cli_run",
    "demo_validate", "run_batch", "run_dataset", "run_imagined", "run_tool", "select_pairs", "summarize", "validate_item",
    "write_report",
]
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
