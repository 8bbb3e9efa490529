"""The paper's 2D feasibility check (appendix A; DESIGN §5), built on shapely.

Sample interior points of the tool's top-down polygon; place each on the target and rotate
the tool between -60° and +60° from the y-axis about it. The tool is feasible if any such
pose lies partly behind the front boundary (where the robot holds it) and overlaps no
obstacle. The same function judges generated tools (their exact polygon) and imagined tools
(the polygon of a decoded mesh's top-down silhouette, ``sim.silhouette``).

Departures from the paper, each for a stated reason:
- Points: the paper samples 100 random interior points. Random points make the verdict of a
  borderline tool depend on the draw, and the two judges (exact polygon, silhouette) would
  draw different points. We use the polygon's vertices pulled 1 mm inside (the tips, where
  reaching tools touch) plus a regular grid filling the rest of the 100: deterministic and
  stable under small changes of the polygon. At most a quarter of the points are vertices, the
  first in ring order: all corners of an exact stick or hook (4 or 6), but for a decoded mesh's
  silhouette of 50-130 vertices one stretch of its outline, with the grid covering the rest.
- "Behind the boundary" needs at least ``min_behind`` (6.5 cm) of tool behind the line: the
  robot needs something to hold. The JACO hand of dm_control's jaco_hand.xml is about 5 cm in
  radius around its grasp point and may not cross the line itself, so a tool that grazes the
  line could be held by no robot; 6.5 cm is what the simulated hand needs (``validate``).
- The proving pose maximises the sum of its obstacle clearance (up to ``clearance_cap``) and its
  extra length behind the line (up to ``behind_cap``), each as a fraction of its cap, among the
  feasible poses of the first chunk of ``chunk`` candidates (ordered by |θ|, most upright first)
  that holds any; ties go to the smallest rotation. The simulator starts from that pose, so it
  should have slack both around the obstacles and for the hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from sim.errors import SpecError
from sim.specs import Pose, TaskSpec, Verdict

REASON_FEASIBLE = "feasible"
REASON_NOT_BEHIND = "cannot reach behind the boundary"
REASON_COLLIDES = "collides with an obstacle in every pose that reaches behind the boundary"
REASON_EMPTY = "tool polygon is empty or invalid"


@dataclass(frozen=True)
class CheckConfig:
    """Parameters of the 2D check."""

    n_points: int = 100  # paper appendix A
    max_angle: float = math.radians(60.0)  # paper appendix A: -60° .. +60° from the y-axis
    n_angles: int = 49  # 2.5° steps; the paper does not give the step
    min_behind: float = 0.065  # [m] tool length that must lie behind the boundary (see module doc)
    inset: float = 0.001  # [m] how far inside the polygon the vertex points are taken
    clearance_cap: float = 0.02  # [m] clearance beyond which poses are considered equally good
    behind_cap: float = 0.04  # [m] extra length behind the line beyond which poses are equally good
    chunk: int = 1024  # poses tested per vectorised shapely call (early exit between chunks)

    def __post_init__(self) -> None:
        if self.n_points < 1:
            raise SpecError(f"CheckConfig.n_points must be >= 1, got {self.n_points}")
        if not 0 <= self.max_angle <= math.pi:
            raise SpecError(f"CheckConfig.max_angle must be in [0, pi] rad, got {self.max_angle}")
        if self.n_angles < 1:
            raise SpecError(f"CheckConfig.n_angles must be >= 1, got {self.n_angles}")
        if min(self.min_behind, self.inset) < 0 or min(self.clearance_cap, self.behind_cap) <= 0:
            raise SpecError("CheckConfig.min_behind and inset must be >= 0 [m], the caps > 0 [m]; got "
                            f"{self.min_behind}, {self.inset}, {self.clearance_cap}, {self.behind_cap}")


def contact_points(polygon: BaseGeometry, n: int = 100, inset: float = 0.001) -> np.ndarray:
    """(k <= n, 2) deterministic interior points [m]: inset vertices first, then a regular grid."""
    if polygon.is_empty or polygon.area <= 0:
        return np.zeros((0, 2))
    inner = polygon.buffer(-inset, join_style="mitre")
    if inner.is_empty:
        inner = polygon
    verts = [np.asarray(p.exterior.coords)[:-1] for p in getattr(inner, "geoms", [inner])]
    vpts = np.concatenate(verts) if verts else np.zeros((0, 2))
    vpts = vpts[: max(0, n // 4)]
    n_grid = n - len(vpts)
    grid = np.zeros((0, 2))
    if n_grid > 0:
        minx, miny, maxx, maxy = polygon.bounds
        step = math.sqrt(polygon.area / n_grid)
        for _ in range(30):  # shrink the step until the grid holds enough points
            xs = np.arange(minx + step / 2, maxx, step)
            ys = np.arange(miny + step / 2, maxy, step)
            gx, gy = np.meshgrid(xs, ys)
            cand = np.stack([gx.ravel(), gy.ravel()], axis=1)
            cand = cand[shapely.contains_xy(polygon, cand[:, 0], cand[:, 1])]
            if len(cand) >= n_grid:
                break
            step *= 0.85
        if len(cand) > n_grid:  # even thinning keeps the grid spread over the polygon
            cand = cand[np.linspace(0, len(cand) - 1, n_grid).round().astype(int)]
        grid = cand
    return np.concatenate([vpts, grid])


def pose_angles(cfg: CheckConfig) -> np.ndarray:
    """The tool angles θ [rad] the check tries: ``n_angles`` evenly over [-max_angle, max_angle] (0 alone for one)."""
    return np.linspace(-cfg.max_angle, cfg.max_angle, cfg.n_angles) if cfg.n_angles > 1 else np.zeros(1)


def rotations(theta: np.ndarray) -> np.ndarray:
    """(..., 2, 2) rotation matrices R(θ) of the angles ``theta`` (..., ) [rad]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (..., 2, 2)


def obstacle_union(task: TaskSpec) -> BaseGeometry | None:
    """The union of the task's obstacle footprints (a shapely shape), None without obstacles."""
    return shapely.union_all([shapely.box(*b.bounds) for b in task.obstacles]) if task.obstacles else None


def check(task: TaskSpec, polygon: BaseGeometry, cfg: CheckConfig = CheckConfig()) -> Verdict:
    """Judges a tool polygon (tool frame, metres) on a task; returns the verdict and proving pose.

    The pose maps a tool-frame point q to the world as R(theta) q + (x, y) with
    theta in [-max_angle, max_angle] measured from the world y-axis.
    """
    if polygon is None or polygon.is_empty or not polygon.is_valid or polygon.area <= 0:
        return Verdict(False, REASON_EMPTY)
    pts = contact_points(polygon, cfg.n_points, cfg.inset)
    thetas = pose_angles(cfg)
    rots = rotations(thetas)  # (A, 2, 2)
    coords = shapely.get_coordinates(polygon)  # every vertex of every ring
    target = np.asarray(task.target, dtype=float)
    # World min-y of every pose without building polygons: min over vertices of (R (v - p)).y + t.y
    vy = np.einsum("aj,vj->av", rots[:, 1, :], coords)  # (A, V)
    py = np.einsum("aj,pj->ap", rots[:, 1, :], pts)  # (A, P)
    min_y = vy.min(axis=1)[:, None] - py + target[1]  # (A, P)
    behind = min_y <= task.boundary_y - cfg.min_behind
    a_idx, p_idx = np.nonzero(behind)
    stats = {"poses": float(behind.size), "behind": float(len(a_idx))}
    if len(a_idx) == 0:
        return Verdict(False, REASON_NOT_BEHIND, stats=stats)
    # Order candidates by |theta| so the early exit keeps the most upright poses.
    order = np.argsort(np.abs(thetas[a_idx]), kind="stable")
    a_idx, p_idx = a_idx[order], p_idx[order]
    offsets = target[None, :] - np.einsum("nij,nj->ni", rots[a_idx], pts[p_idx])  # (N, 2) tool origin
    # Extra length behind the line, as a fraction of its cap: part of the proving pose's score.
    extra = np.clip((task.boundary_y - cfg.min_behind - min_y[a_idx, p_idx]) / cfg.behind_cap, 0.0, 1.0)
    if not task.obstacles:
        k = int(np.argmax(extra))
        return Verdict(True, REASON_FEASIBLE, _pose(thetas, pts, offsets, a_idx, p_idx, k), stats)
    obstacles = obstacle_union(task)
    shapely.prepare(obstacles)
    for start in range(0, len(a_idx), cfg.chunk):
        sl = slice(start, start + cfg.chunk)
        geoms = placed_copies(polygon, rots[a_idx[sl]], offsets[sl])
        free = ~shapely.intersects(obstacles, geoms)
        if free.any():
            idx = np.nonzero(free)[0]
            clearance = np.minimum(shapely.distance(obstacles, geoms[idx]), cfg.clearance_cap)
            score = clearance / cfg.clearance_cap + extra[start + idx]
            k = int(np.argmax(score))  # argmax keeps the first (most upright) among ties
            best = idx[k]
            stats["clearance"] = float(clearance[k])
            return Verdict(True, REASON_FEASIBLE, _pose(thetas, pts, offsets, a_idx, p_idx, start + best), stats)
    return Verdict(False, REASON_COLLIDES, stats=stats)


def _pose(thetas, pts, offsets, a_idx, p_idx, k: int) -> Pose:
    return Pose(float(offsets[k, 0]), float(offsets[k, 1]), float(thetas[a_idx[k]]),
                (float(pts[p_idx[k], 0]), float(pts[p_idx[k], 1])))


def placed_copies(polygon: BaseGeometry, rots: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(N,) copies of ``polygon`` moved by rotation (N,2,2) then translation (N,2), vectorised."""
    n = len(rots)
    geoms = np.full(n, polygon, dtype=object)
    n_coords = len(shapely.get_coordinates(polygon))

    def move(c: np.ndarray) -> np.ndarray:
        c = c.reshape(n, n_coords, 2)
        return (np.einsum("nij,nvj->nvi", rots, c) + offsets[:, None, :]).reshape(-1, 2)

    return shapely.transform(geoms, move)


def place(polygon: BaseGeometry, pose: Pose) -> BaseGeometry:
    """The tool polygon moved to ``pose`` in the world frame."""
    return placed_copies(polygon, rotations(np.array([pose.theta])), np.array([[pose.x, pose.y]]))[0]


def pose_violations(task: TaskSpec, polygon: BaseGeometry, pose: Pose, cfg: CheckConfig = CheckConfig()) -> list[str]:
    """The constraints a given pose breaks (empty if it satisfies all): for diagnosis and tests."""
    placed = place(polygon, pose)
    out = []
    if abs(pose.theta) > cfg.max_angle + 1e-9:
        out.append(f"rotation {math.degrees(pose.theta):.1f}° beyond ±{math.degrees(cfg.max_angle):.0f}°")
    if placed.bounds[1] > task.boundary_y - cfg.min_behind:
        out.append(REASON_NOT_BEHIND)
    for i, b in enumerate(task.obstacles):
        if placed.intersects(shapely.box(*b.bounds)):
            out.append(f"overlaps obstacle {i}")
    return out
