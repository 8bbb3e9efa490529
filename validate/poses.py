"""Candidate tool poses for the robot, drawn from the 2D check's own pose set (``sim.feasibility``).

The 2D check proves feasibility with *a* pose: the one with the most obstacle clearance (up to
2 cm) plus extra length behind its 6.5 cm minimum (up to 4 cm), ``sim.feasibility``. The robot may
still fail there (the hand's grasp point is inset from the outline, the arm must clear the
obstacles too). When no pose is given, or when the given one fails and a retry is asked for, the
same pose set (the check's contact points times its rotations) is ranked for the robot and the
best few are tried:

1. no overlap with an obstacle;
2. enough tool behind the boundary for the hand (``GraspConfig`` clearance plus inset);
3. the most tool behind the boundary, up to that need;
4. the largest obstacle clearance, capped as in the 2D check;
5. the smallest rotation.

A second ranking puts an obstacle clearance of at least ``PLACEMENT_MARGIN`` (what the arm can
place the tool to) right after rule 1. The two take turns, that one first, so a tool squeezed
between hand room and obstacle clearance gets the best pose of each tried.

A tool the 2D check rejects still gets its best-ranked pose tried, so the simulator says why it
fails (a collision, or no grasp behind the boundary).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from sim.specs import Pose, TaskSpec
from validate.errors import ConfigError

#: Obstacle clearance [m] below which a pose ranks after those above it: the arm places the tool
#: to about 2 mm (cross-check over the val split: IK error up to 0.9 mm plus a tracking error of
#: 2.2 mrad, about 1 mm at the tool), and 2D-feasible poses with 0.0-0.4 mm clearance collided.
PLACEMENT_MARGIN = 0.002


@dataclass(frozen=True)
class PoseSearchConfig:
    """How many poses are tried.

    Attributes:
      attempts: poses tried when none is given (the best-ranked first).
      retry_given_pose: after a given pose fails, also try ``attempts - 1`` ranked ones.
      min_spacing: two tried poses differ by at least this in contact point [m] or 10 degrees.
    """

    attempts: int = 3
    retry_given_pose: bool = False
    min_spacing: float = 0.03

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ConfigError(f"PoseSearchConfig.attempts must be >= 1, got {self.attempts}")
        if self.min_spacing < 0:
            raise ConfigError(f"PoseSearchConfig.min_spacing must be >= 0 [m], got {self.min_spacing}")


def ranked_poses(task: TaskSpec, footprint: Polygon, need_behind: float, n: int,
                 min_spacing: float = 0.03, tried: tuple[Pose, ...] = ()) -> list[Pose]:
    """Up to ``n`` poses of ``footprint`` (tool frame) on ``task``'s target, best first (see module doc).

    ``need_behind`` is the tool length [m] the hand needs behind the boundary; ``tried`` are poses
    already tried, which none of the returned ones repeats (up to float rounding). A neighbour of a
    tried pose is kept: in the val cross-check (``docs/results/crosscheck.md``), the same contact
    point turned by 2.5 degrees pressed the button for 4 tools whose proving pose collided.
    """
    from sim.feasibility import CheckConfig, contact_points, obstacle_union, placed_copies, pose_angles, rotations

    check = CheckConfig()
    pts = contact_points(footprint, check.n_points, check.inset)
    if len(pts) == 0:
        return []
    thetas = pose_angles(check)
    rots = rotations(thetas)  # (A, 2, 2)
    target = np.asarray(task.target, dtype=float)
    a_idx, p_idx = np.meshgrid(np.arange(len(thetas)), np.arange(len(pts)), indexing="ij")
    a_idx, p_idx = a_idx.ravel(), p_idx.ravel()
    offsets = target[None, :] - np.einsum("nij,nj->ni", rots[a_idx], pts[p_idx])
    coords = shapely.get_coordinates(footprint)
    min_y = (np.einsum("nj,vj->nv", rots[a_idx, 1, :], coords)).min(axis=1) + offsets[:, 1]
    behind = task.boundary_y - min_y
    overlap = np.zeros(len(a_idx))
    clearance = np.full(len(a_idx), check.clearance_cap)
    if task.obstacles:
        obstacles = obstacle_union(task)
        placed = placed_copies(footprint, rots[a_idx], offsets)
        overlap = shapely.area(shapely.intersection(placed, obstacles))
        clearance = np.minimum(shapely.distance(placed, obstacles), check.clearance_cap)
    base = (np.abs(thetas[a_idx]), -clearance, -np.minimum(behind, need_behind), behind < need_behind)
    margin_first = np.lexsort(base + (clearance < PLACEMENT_MARGIN, overlap > 0))
    behind_first = np.lexsort(base + (overlap > 0,))
    chosen: list[Pose] = []
    for k in _interleave(margin_first, behind_first):
        pose = Pose(float(offsets[k, 0]), float(offsets[k, 1]), float(thetas[a_idx[k]]),
                    (float(pts[p_idx[k], 0]), float(pts[p_idx[k], 1])))
        if not any(_same(pose, t) for t in tried) and all(_distinct(pose, other, min_spacing) for other in chosen):
            chosen.append(pose)
        if len(chosen) == n:
            break
    return chosen


def _interleave(a: np.ndarray, b: np.ndarray):
    """a[0], b[0], a[1], b[1], ...: the two rankings take turns."""
    for x, y in zip(a, b):
        yield int(x)
        yield int(y)


def _same(a: Pose, b: Pose, tol: float = 1e-9) -> bool:
    """The same pose up to float rounding [m, rad]."""
    return max(abs(a.x - b.x), abs(a.y - b.y), abs(a.theta - b.theta), *(abs(u - v) for u, v in zip(a.contact, b.contact))) <= tol


def _distinct(a: Pose, b: Pose, spacing: float) -> bool:
    """Poses another attempt is worth: a different contact point or angle (never the same pose twice,
    even at ``spacing`` 0)."""
    return a != b and (math.dist(a.contact, b.contact) >= spacing or abs(a.theta - b.theta) >= math.radians(10.0))
