"""Scenario types A-E, the 2D feasibility check, rendering and the dataset (DESIGN §1-5).

Public API (importing it does not import MuJoCo, so ``sim.gl.configure()`` can still choose
the GL backend)::

    from sim import TaskSpec, ToolSpec, Pose, Verdict, check, CheckConfig
    verdict = check(task, models.tools.footprint(tool))

Rendering lives in ``sim.render``, samplers in ``sim.scenarios``, datasets in ``sim.dataset``,
the reading of a task image back into its spec in ``sim.task_image``.
"""

from sim.errors import DatasetError, RenderError, SimError, SpecError
from sim.feasibility import CheckConfig, check
from sim.specs import SCENARIO_TYPES, Box, Pose, TaskSpec, ToolSpec, Verdict

__all__ = ["SCENARIO_TYPES", "Box", "CheckConfig", "DatasetError", "Pose", "RenderError", "SimError", "SpecError",
           "TaskSpec", "ToolSpec", "Verdict", "check"]
