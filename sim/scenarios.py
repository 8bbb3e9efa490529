"""Samplers for the five scenario types A–E (DESIGN §4) and for tools.

Every sampler takes a ``numpy.random.Generator`` and returns a spec, so a task is a pure
function of its seed. Ranges are in metres in the world frame of DESIGN §3 (front boundary
y_b = 0, workspace x in [-0.45, 0.45], y in [0, 0.6]).

- A: the target alone beyond the boundary; target x ∈ [-0.25, 0.25], y ∈ [0.08, 0.55].
- B: the target behind a gap in an obstacle band spanning the workspace; gap centre
  x ∈ [-0.2, 0.2], gap width ∈ [0.03, 0.09], band front y ∈ [0.10, 0.30], band depth
  ∈ [0.03, 0.08], target 0.03–0.12 behind the band and up to ``B_TARGET_SPREAD`` to either
  side of the gap centre (see there).
- C: the target directly behind a wall, both ends open; target x ∈ [-0.1, 0.1],
  y ∈ [0.25, 0.50]; wall width ∈ [0.36, 0.44], depth ∈ [0.02, 0.04], target centre
  0.02–0.035 behind it.
- D: as C, the wall reaching one side line (closed side left or right, equally likely).
- E: as D with the open side narrowed to a passage by a second box, or as C with both
  ends narrowed; passage width ∈ [0.045, 0.09].

The C/D wall is wide enough that no stick can pass around it within ±60°: the stick would have
to clear half the wall (>= 0.18 m) over at most (0.035 + 0.04) · tan 60° ≈ 0.13 m, so a hook is needed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.errors import SpecError
from sim.specs import HOOK_SIDES, N_TEXTURES, SCENARIO_TYPES, Box, TaskSpec, ToolSpec
from sim.specs import WORKSPACE_HALF_WIDTH as XW

#: Tool parameter ranges [m] (DESIGN §3: sticks and L-hooks of varying dimensions).
TOOL_RANGES = {
    "handle_length": (0.15, 0.60),
    "handle_width": (0.015, 0.07),
    "thickness": (0.015, 0.03),
    "hook_length": (0.05, 0.26),
}
OBSTACLE_HEIGHT = 0.12  # [m] taller than any tool is thick, so tools cannot pass over

#: [m] B's target lies uniformly within this distance of the gap centre along the band. Sampler
#: version 1 kept it within a quarter of the gap width: then no training pair made the target's
#: place along the band matter, σ never learnt it and called tools feasible through any gap,
#: also through E's narrow passages beside a wall (``benchmarks/gap_alignment_probe.py``). At
#: 0.10 m a quarter of a 150-tool library is feasible for a B task, against a third before, and
#: every task stays solvable. What it changed: ``docs/results/imagination-val/README.md``.
B_TARGET_SPREAD = 0.10

#: Versions of the task samplers; a dataset build records its version (``sim.dataset.build``),
#: so a build made by other samplers is never resumed or mistaken for this one.
#: 1: B's target within a quarter of the gap width of its centre; 2: within ``B_TARGET_SPREAD``.
SAMPLER_VERSIONS = (1, 2)
SAMPLER_VERSION = 2


def sample_tool(rng: np.random.Generator) -> ToolSpec:
    """A stick or a hook (probability 1/2 each) with uniform dimensions in ``TOOL_RANGES``."""
    u = {k: float(rng.uniform(*v)) for k, v in TOOL_RANGES.items()}
    kind = "stick" if rng.random() < 0.5 else "hook"
    side = HOOK_SIDES[int(rng.integers(2))]
    texture = int(rng.integers(N_TEXTURES))
    return ToolSpec(kind, round(u["handle_length"], 4), round(u["handle_width"], 4), round(u["thickness"], 4),
                    round(u["hook_length"], 4) if kind == "hook" else 0.0, side, texture)


def _box(xmin: float, ymin: float, xmax: float, ymax: float) -> Box:
    return Box.from_bounds(round(xmin, 4), round(ymin, 4), round(xmax, 4), round(ymax, 4), OBSTACLE_HEIGHT)


def sample_a(rng: np.random.Generator) -> TaskSpec:
    return TaskSpec("A", (round(rng.uniform(-0.25, 0.25), 4), round(rng.uniform(0.08, 0.55), 4)))


def sample_b(rng: np.random.Generator, spread: float | None = B_TARGET_SPREAD) -> TaskSpec:
    """``spread``: the target's largest distance from the gap centre along the band [m];
    None: a quarter of the gap width (sampler version 1)."""
    xg, gap = rng.uniform(-0.2, 0.2), rng.uniform(0.03, 0.09)
    y0, depth = rng.uniform(0.10, 0.30), rng.uniform(0.03, 0.08)
    half = gap / 4 if spread is None else spread
    target = (round(xg + rng.uniform(-half, half), 4), round(y0 + depth + rng.uniform(0.03, 0.12), 4))
    obstacles = (_box(-XW, y0, xg - gap / 2, y0 + depth), _box(xg + gap / 2, y0, XW, y0 + depth))
    return TaskSpec("B", target, obstacles)


def _wall(rng: np.random.Generator) -> tuple[tuple[float, float], tuple[float, float, float, float]]:
    """(target, (xmin, xmax, ymin, ymax) of the C/D/E wall directly before the target)."""
    tx, ty = rng.uniform(-0.1, 0.1), rng.uniform(0.25, 0.50)
    width, depth, behind = rng.uniform(0.36, 0.44), rng.uniform(0.02, 0.04), rng.uniform(0.02, 0.035)
    y1 = ty - behind
    return (round(tx, 4), round(ty, 4)), (tx - width / 2, tx + width / 2, y1 - depth, y1)


def sample_c(rng: np.random.Generator) -> TaskSpec:
    target, (x0, x1, y0, y1) = _wall(rng)
    return TaskSpec("C", target, (_box(x0, y0, x1, y1),))


def sample_d(rng: np.random.Generator) -> TaskSpec:
    target, (x0, x1, y0, y1) = _wall(rng)
    closed_left = rng.random() < 0.5
    wall = _box(-XW, y0, x1, y1) if closed_left else _box(x0, y0, XW, y1)
    return TaskSpec("D", target, (wall,))


def sample_e(rng: np.random.Generator) -> TaskSpec:
    """A wall before the target whose open end(s) leave only a narrow passage."""
    target, (x0, x1, y0, y1) = _wall(rng)
    ylo, yhi = y0 - rng.uniform(0.0, 0.04), y1
    if rng.random() < 0.5:  # one side closed, the other a passage: hook side + width + length
        gap = rng.uniform(0.045, 0.09)
        if rng.random() < 0.5:
            boxes = (_box(-XW, y0, x1, y1), _box(x1 + gap, ylo, XW, yhi))
        else:
            boxes = (_box(x0, y0, XW, y1), _box(-XW, ylo, x0 - gap, yhi))
    else:  # both ends narrowed: hook + width + length
        g0, g1 = rng.uniform(0.045, 0.09, size=2)
        boxes = (_box(x0, y0, x1, y1), _box(-XW, ylo, x0 - g0, yhi), _box(x1 + g1, ylo, XW, yhi))
    return TaskSpec("E", target, boxes)


SAMPLERS: dict[str, Callable[[np.random.Generator], TaskSpec]] = {
    "A": sample_a, "B": sample_b, "C": sample_c, "D": sample_d, "E": sample_e,
}
if set(SAMPLERS) != set(SCENARIO_TYPES):  # a new type needs both: its letter in sim.specs, its sampler here
    raise SpecError(f"sim.scenarios.SAMPLERS has types {sorted(SAMPLERS)}, sim.specs.SCENARIO_TYPES "
                    f"{list(SCENARIO_TYPES)}; they must name the same types")
#: Types whose walls no stick can pass (the module docstring): a build's search for a tool that
#: solves such a task skips the sticks of its library (``sim.dataset.build``).
HOOK_ONLY = frozenset("CDE")


def sample_task(scenario: str, rng: np.random.Generator, version: int = SAMPLER_VERSION) -> TaskSpec:
    """A task of the given scenario type, drawn by the samplers of ``version``."""
    if scenario not in SAMPLERS:
        raise SpecError(f"unknown scenario type {scenario!r}; valid types are {list(SCENARIO_TYPES)}")
    if version not in SAMPLER_VERSIONS:
        raise SpecError(f"unknown sampler version {version!r}; valid versions are {list(SAMPLER_VERSIONS)}")
    if scenario == "B" and version == 1:
        return sample_b(rng, spread=None)
    return SAMPLERS[scenario](rng)
