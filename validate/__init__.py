"""Robot-in-the-loop validation (DESIGN §7): a tool mesh is decomposed into CoACD hulls, held by the
Kinova JACO of dm_control behind the boundary, planned with mink IK and must physically press the
button in a MuJoCo rollout.

Public API::

    from validate import run_tool, run_batch, BatchItem, ValidateConfig, SimVerdict
    verdict = run_tool(task, "tool.obj", pose)      # pose: e.g. sim.feasibility.check(...).pose
    results = run_batch(items, workers=2)           # errors become "error" verdicts
"""

from validate.api import ValidateConfig, run_tool
from validate.batch import BatchItem, BatchResult, run_batch, validate_item
from validate.cli import ValidateArgs, build_parser, cli_main
from validate.errors import ConfigError, MeshError, SceneError, ValidateError
from validate.verdict import REASONS, SimVerdict

__all__ = [
    "REASONS", "BatchItem", "BatchResult", "ConfigError", "MeshError", "SceneError", "SimVerdict",
    "ValidateArgs", "ValidateConfig", "ValidateError", "build_parser", "cli_main", "run_batch", "run_tool",
    "validate_item",
]
