"""The outcome of a robot-in-the-loop check (DESIGN §7): a reason from a fixed set and its evidence."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from sim.specs import Pose

SUCCESS = "success"
#: IK found no arm configuration that puts the tool on its pose (configuration limits, reach).
UNREACHABLE = "unreachable"
#: The tool or the arm touched an obstacle (or the arm the table or the button) in the plan or rollout.
COLLISION = "collision"
#: The pose is only reachable with an arm link past the front boundary y = y_b.
BOUNDARY = "boundary"
#: The rollout ended without the button's slide joint passing the press threshold.
NOT_PRESSED = "not-pressed"
#: The simulation diverged (non-finite state or MuJoCo's bad-acceleration warning).
UNSTABLE = "unstable"
#: The mesh could not be taken in (empty, non-finite, degenerate) or the scene failed to compile.
ERROR = "error"

REASONS: tuple[str, ...] = (SUCCESS, UNREACHABLE, COLLISION, BOUNDARY, NOT_PRESSED, UNSTABLE, ERROR)


@dataclass(frozen=True)
class SimVerdict:
    """Result of validating one tool on one task in MuJoCo.

    Attributes:
      success: the button was physically pressed with no collision and no arm link past y_b.
      reason: one of ``REASONS``.
      detail: human-readable evidence (which geoms touched, the IK error, the error message).
      pose: the planar tool pose that was tried (``None`` when none could be found).
      stats: numbers: ``press_depth`` [m], ``ik_error`` [m], ``sim_time`` [s], timings [s], ...
      video: path of the rendered rollout, if one was written.
    """

    success: bool
    reason: str
    detail: str = ""
    pose: Pose | None = None
    stats: dict[str, float] = field(default_factory=dict)
    video: str | None = None

    def __post_init__(self) -> None:
        if self.reason not in REASONS:
            raise ValueError(f"SimVerdict.reason must be one of {list(REASONS)}, got {self.reason!r}")
        if self.success != (self.reason == SUCCESS):
            raise ValueError(f"SimVerdict.success={self.success} contradicts reason={self.reason!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "reason": self.reason,
            "detail": self.detail,
            "pose": None if self.pose is None else self.pose.to_dict(),
            "stats": {k: float(v) for k, v in self.stats.items()},
            "video": self.video,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimVerdict:
        pose = d.get("pose")
        return cls(bool(d["success"]), str(d["reason"]), str(d.get("detail", "")),
                   None if pose is None else Pose.from_dict(pose),
                   {k: math.nan if v is None else v for k, v in d.get("stats", {}).items()},  # null: not measured
                   d.get("video"))
