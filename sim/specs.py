"""Plain records that cross package boundaries (DESIGN §1): tasks, tools, poses, verdicts.

All lengths are in metres [m], angles in radians [rad], in the world frame of DESIGN §3
(x to the right, y away from the robot, z up, table top at z = 0, front boundary at y = y_b).
Every record validates itself in ``__post_init__`` and round-trips through plain dicts
(``to_dict`` / ``from_dict``) so it can be stored with each dataset sample as JSON.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from models.cameras import TOOL_VIEW_EXTENT
from sim.errors import SpecError

SCENARIO_TYPES: tuple[str, ...] = ("A", "B", "C", "D", "E")
TOOL_KINDS: tuple[str, ...] = ("stick", "hook")
HOOK_SIDES: tuple[str, ...] = ("left", "right")
#: Number of texture presets in ``models.tools.TEXTURES`` (kept here so specs need no MuJoCo).
N_TEXTURES = 8
#: Workspace delimited by the three red lines [m] (DESIGN §3): x in [-X, X], y in [y_b, y_b + DEPTH]
#: (``models.world`` draws them; kept here so that a task's target can be checked against them).
WORKSPACE_HALF_WIDTH = 0.45
WORKSPACE_DEPTH = 0.60


def _number(value: object) -> bool:
    """An int or float, not a bool (JSON's true is no length)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive(owner: str, name: str, value: float, upper: float | None = None) -> None:
    if not _number(value) or not math.isfinite(value) or value <= 0:
        raise SpecError(f"{owner}.{name} must be a finite positive length [m], got {value!r}")
    if upper is not None and value > upper:
        raise SpecError(f"{owner}.{name} must be at most {upper} m, got {value!r}")


def _finite(owner: str, name: str, value: float) -> None:
    if not _number(value) or not math.isfinite(value):
        raise SpecError(f"{owner}.{name} must be a finite number, got {value!r}")


def _choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise SpecError(f"{owner}.{name} must be one of {list(choices)}, got {value!r}")


#: Largest tool dimension accepted [m]: the tool cameras frame 0.75 m (models.cameras).
MAX_TOOL_EXTENT = 0.7


@dataclass(frozen=True)
class ToolSpec:
    """A straight stick or an L-shaped hook lying flat on the table (DESIGN §3).

    The handle runs along +y and is ``handle_length`` long; a hook is a bar of the handle's
    width at the far (+y) end of the handle reaching ``hook_length`` beyond the handle's edge
    towards -x (``left``) or +x (``right``). The tool frame has its origin at the centre of the
    tool's bounding box (``models.tools.footprint``), so every tool is centred in its views.
    """

    kind: str
    handle_length: float
    handle_width: float
    thickness: float
    hook_length: float = 0.0
    hook_side: str = "right"
    texture: int = 0

    def __post_init__(self) -> None:
        _choice("ToolSpec", "kind", self.kind, TOOL_KINDS)
        _positive("ToolSpec", "handle_length", self.handle_length, MAX_TOOL_EXTENT)
        _positive("ToolSpec", "handle_width", self.handle_width, 0.2)
        _positive("ToolSpec", "thickness", self.thickness, 0.1)
        _choice("ToolSpec", "hook_side", self.hook_side, HOOK_SIDES)
        if not isinstance(self.texture, int) or isinstance(self.texture, bool) or not 0 <= self.texture < N_TEXTURES:
            raise SpecError(f"ToolSpec.texture must be an int in [0, {N_TEXTURES}), got {self.texture!r}")
        if self.kind == "hook":
            _positive("ToolSpec", "hook_length", self.hook_length, MAX_TOOL_EXTENT)
            if self.handle_width >= self.handle_length:
                raise SpecError(
                    f"ToolSpec.handle_width ({self.handle_width}) must be below handle_length "
                    f"({self.handle_length}) for a hook"
                )
        elif self.hook_length != 0.0:
            raise SpecError(f"ToolSpec.hook_length must be 0 for a {self.kind}, got {self.hook_length!r}")
        span = math.hypot(self.handle_width + self.hook_length, self.handle_length)  # the footprint's diagonal
        if span >= TOOL_VIEW_EXTENT:  # centred in its views, a tool within it is seen whole from every side
            raise SpecError(f"ToolSpec: the tool's footprint is {span:.3f} m across its diagonal (handle_width + "
                            f"hook_length by handle_length); the tool cameras frame {TOOL_VIEW_EXTENT} m, so it must "
                            f"be less")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def mirrored(self) -> ToolSpec:
        """The tool mirrored left to right: a hook's side swapped, a stick unchanged."""
        if self.kind != "hook":
            return self
        return dataclasses.replace(self, hook_side=HOOK_SIDES[1 - HOOK_SIDES.index(self.hook_side)])

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ToolSpec:
        return _from_dict(cls, d)


@dataclass(frozen=True)
class Box:
    """An axis-aligned obstacle box standing on the table: centre (cx, cy), half sizes [m]."""

    cx: float
    cy: float
    hx: float
    hy: float
    height: float = 0.12

    def __post_init__(self) -> None:
        _finite("Box", "cx", self.cx)
        _finite("Box", "cy", self.cy)
        _positive("Box", "hx", self.hx)
        _positive("Box", "hy", self.hy)
        _positive("Box", "height", self.height)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m]."""
        return (self.cx - self.hx, self.cy - self.hy, self.cx + self.hx, self.cy + self.hy)

    @classmethod
    def from_bounds(cls, xmin: float, ymin: float, xmax: float, ymax: float, height: float = 0.12) -> Box:
        if not (xmax > xmin and ymax > ymin):
            raise SpecError(f"Box bounds must have xmax > xmin and ymax > ymin, got {(xmin, ymin, xmax, ymax)}")
        return cls((xmin + xmax) / 2, (ymin + ymax) / 2, (xmax - xmin) / 2, (ymax - ymin) / 2, height)


@dataclass(frozen=True)
class TaskSpec:
    """A reaching task: a target button beyond the front boundary and blue obstacle boxes."""

    scenario: str
    target: tuple[float, float]
    obstacles: tuple[Box, ...] = ()
    boundary_y: float = 0.0
    target_radius: float = 0.015

    def __post_init__(self) -> None:
        _choice("TaskSpec", "scenario", self.scenario, SCENARIO_TYPES)
        if not isinstance(self.target, (tuple, list)) or len(self.target) != 2:
            raise SpecError(f"TaskSpec.target must be (x, y) [m], got {self.target!r}")
        for v in self.target:
            _finite("TaskSpec", "target", v)
        _finite("TaskSpec", "boundary_y", self.boundary_y)
        _positive("TaskSpec", "target_radius", self.target_radius, 0.1)
        if self.target[1] <= self.boundary_y:
            raise SpecError(
                f"TaskSpec.target y ({self.target[1]}) must lie beyond the boundary y_b = {self.boundary_y}"
            )
        x, y = self.target
        if abs(x) + self.target_radius > WORKSPACE_HALF_WIDTH or y > self.boundary_y + WORKSPACE_DEPTH:
            raise SpecError(f"TaskSpec.target ({x}, {y}) must lie in the workspace: the button (radius "
                            f"{self.target_radius}) between the red side lines at x = ±{WORKSPACE_HALF_WIDTH}, its "
                            f"centre at most {WORKSPACE_DEPTH} beyond the boundary y_b = {self.boundary_y} [m]")
        for o in self.obstacles:
            if not isinstance(o, Box):
                raise SpecError(f"TaskSpec.obstacles must hold Box records, got {type(o).__name__}")

    def mirrored(self) -> TaskSpec:
        """The task mirrored about x = 0 (target and boxes); the world is symmetric in x."""
        boxes = tuple(Box.from_bounds(-b.bounds[2], b.bounds[1], -b.bounds[0], b.bounds[3], b.height)
                      for b in self.obstacles)
        return dataclasses.replace(self, target=(-self.target[0], self.target[1]), obstacles=boxes)

    def grown(self, margin: float) -> TaskSpec:
        """The task with every obstacle grown by ``margin`` [m] on each side: a tool the 2D check
        accepts on it has a pose that clears the real obstacles by at least that much."""
        if not 0 <= margin < math.inf:
            raise SpecError(f"an obstacle margin must be >= 0 and finite [m], got {margin}")
        boxes = tuple(dataclasses.replace(b, hx=b.hx + margin, hy=b.hy + margin) for b in self.obstacles)
        return dataclasses.replace(self, obstacles=boxes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TaskSpec:
        d = dict(_mapping(cls, d))
        if isinstance(d.get("target"), list):
            d["target"] = tuple(d["target"])
        obstacles = d.get("obstacles", ())
        if not isinstance(obstacles, list | tuple):
            raise SpecError(f"TaskSpec: obstacles must be a list of boxes, got {type(obstacles).__name__}")
        boxes = []
        for i, o in enumerate(obstacles):
            try:
                boxes.append(_from_dict(Box, o))
            except SpecError as exc:
                raise SpecError(f"TaskSpec.obstacles[{i}]: {exc}") from None
        d["obstacles"] = tuple(boxes)
        return _from_dict(cls, d)


@dataclass(frozen=True)
class Pose:
    """A planar tool pose: the tool frame's origin (x, y) [m] and yaw ``theta`` [rad] in the world.

    ``contact`` is the tool-frame point [m] placed on the target (DESIGN §5).
    A tool-frame point q maps to the world as R(theta) q + (x, y).
    """

    x: float
    y: float
    theta: float
    contact: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("x", "y", "theta"):
            _finite("Pose", name, getattr(self, name))
        if not isinstance(self.contact, (tuple, list)) or len(self.contact) != 2:
            raise SpecError(f"Pose.contact must be two numbers (a tool-frame point [m]), got {self.contact!r}")
        for v in self.contact:
            _finite("Pose", "contact", v)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Pose:
        d = dict(_mapping(cls, d))
        if isinstance(d.get("contact"), list):
            d["contact"] = tuple(d["contact"])
        return _from_dict(cls, d)


@dataclass(frozen=True)
class Verdict:
    """The outcome of a feasibility judgement: feasible or not, the proving pose, the reason."""

    feasible: bool
    reason: str
    pose: Pose | None = None
    stats: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "feasible": self.feasible,
            "reason": self.reason,
            "pose": None if self.pose is None else self.pose.to_dict(),
            "stats": dict(self.stats),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Verdict:
        pose = d.get("pose")
        return cls(bool(d["feasible"]), str(d["reason"]), None if pose is None else Pose.from_dict(pose),
                   {k: math.nan if v is None else v for k, v in d.get("stats", {}).items()})  # null: not measured


def _mapping(cls: type, d: Any) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise SpecError(f"{cls.__name__}: expected a JSON object of its fields "
                        f"{[f.name for f in dataclasses.fields(cls)]}, got {type(d).__name__} {str(d)[:60]!r}")
    return d


def _from_dict(cls: type, d: dict[str, Any]) -> Any:
    d = _mapping(cls, d)
    fields = dataclasses.fields(cls)
    names = {f.name for f in fields}
    unknown = set(d) - names
    if unknown:
        raise SpecError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}; valid fields are {sorted(names)}")
    missing = [f.name for f in fields if f.name not in d and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise SpecError(f"{cls.__name__}: missing field(s) {missing}; required are "
                        f"{[f.name for f in fields if f.default is dataclasses.MISSING]}")
    try:
        return cls(**d)
    except TypeError as exc:
        raise SpecError(f"{cls.__name__}: {exc}") from exc


def dumps(obj: TaskSpec | ToolSpec | Pose | Verdict) -> str:
    """Canonical JSON of a record (sorted keys) for storage and hashing."""
    return json.dumps(obj.to_dict(), sort_keys=True, separators=(",", ":"))
