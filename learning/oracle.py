"""The oracle baseline: search the parametric stick/hook family directly with the 2D check.

It knows the task geometry and the tool family, so it bounds what any imagination method
judged by the same check can reach (the ceiling row of Table 1). Candidates are a fixed grid
over ``sim.scenarios.TOOL_RANGES``, ordered from the most to the least capable (long, thin,
long-hooked first) so that most tasks are solved after a few checks.
"""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np

from sim.feasibility import CheckConfig, check
from sim.scenarios import TOOL_RANGES
from sim.specs import TaskSpec, ToolSpec, Verdict


@cache
def candidates() -> tuple[ToolSpec, ...]:
    """The oracle's search grid: 9 lengths x 3 widths sticks and 7 x 2 x 7 x 2 hooks."""
    lo, hi = TOOL_RANGES["handle_length"]
    lengths = np.round(np.linspace(hi, lo + 0.05, 9), 3)
    widths = (0.015, 0.03, 0.05)
    hooks = np.round(np.linspace(TOOL_RANGES["hook_length"][1], 0.08, 7), 3)
    out = [ToolSpec("stick", float(L), w, 0.02) for w, L in itertools.product(widths, lengths)]
    for w, h, L, side in itertools.product(widths[:2], hooks, lengths[:7], ("left", "right")):
        out.append(ToolSpec("hook", float(L), w, 0.02, float(h), side))
    return tuple(out)


def oracle(task: TaskSpec, cfg: CheckConfig = CheckConfig()) -> tuple[ToolSpec | None, Verdict | None, int]:
    """(first feasible candidate, its verdict, candidates tried); (None, None, n) if none works."""
    from models.tools import footprint

    for k, tool in enumerate(candidates(), start=1):
        v = check(task, footprint(tool), cfg)
        if v.feasible:
            return tool, v, k
    return None, None, len(candidates())
