"""Template meshes deformed by the mesh decoder psi' and their fixed topology operators.

SoftRas (Liu et al. 2019, ``examples/recon``) deforms a 642-vertex / 1,280-face sphere. Our
tools are long, thin, flat boxes (sticks) or two boxes in an L (hooks) (DESIGN §3), so the
default template is a departure: a box surface subdivided on a grid and scaled to the
proportions of an average tool. Its flat faces and sharp edges are what every tool has, the
vertex density along the handle (31 segments) is where the silhouettes need it, and it starts
the decoder at a plausible stick rather than a ball. The SoftRas-like sphere stays available
(``kind="ellipsoid"``: an icosphere stretched to the same proportions).

NMR's decoder keeps each vertex in the octant (relative to a learned centroid) of its template
position (``networks.MeshDecoder``), so no template vertex may lie on a coordinate plane:
the box grid uses odd segment counts and the icosphere is turned by a fixed small rotation.

All vertices are in metres in the tool frame (origin at the tool's bounding-box centre, handle
along +y, thickness along z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from learning.errors import LearningError

TEMPLATE_KINDS = ("box", "ellipsoid")
#: Half extents of the default template [m]: the middle of the tool ranges of DESIGN §3 /
#: sim.specs (handle 0.15-0.70 m long, 1.5-7 cm wide, 1.5-3 cm thick), a 0.42 x 0.04 x 0.022 m stick.
DEFAULT_HALF_EXTENTS = (0.02, 0.21, 0.011)


@dataclass(frozen=True)
class TemplateConfig:
    """Which template the decoder deforms.

    Attributes:
      kind: ``box`` (grid-subdivided box, default) or ``ellipsoid`` (SoftRas-like icosphere).
      segments: box grid segments along (x, y, z); odd, so no vertex lies on a symmetry plane.
      subdivisions: icosphere subdivisions (3 gives SoftRas' 642 vertices / 1,280 faces).
      half_extents: (3,) half sizes of the template [m].
    """

    kind: str = field(default="box", metadata={"help": "psi' template: box or ellipsoid", "choices": TEMPLATE_KINDS})
    segments: tuple[int, int, int] = field(default=(7, 31, 1), metadata={
        "help": "box template: grid segments along x y z (odd)"})
    subdivisions: int = field(default=3, metadata={"help": "ellipsoid template: icosphere subdivisions"})
    half_extents: tuple[float, float, float] = field(default=DEFAULT_HALF_EXTENTS, metadata={
        "help": "template half sizes x y z [m]"})

    def __post_init__(self) -> None:
        if self.kind not in TEMPLATE_KINDS:
            raise LearningError(f"TemplateConfig.kind must be one of {list(TEMPLATE_KINDS)}, got {self.kind!r}")
        seg = tuple(self.segments)
        if len(seg) != 3 or not all(isinstance(s, int) and s >= 1 and s % 2 == 1 for s in seg):
            raise LearningError(f"TemplateConfig.segments must be three odd positive ints (x, y, z), got {self.segments!r}")
        if not isinstance(self.subdivisions, int) or not 0 <= self.subdivisions <= 5:
            raise LearningError(f"TemplateConfig.subdivisions must be an int in [0, 5], got {self.subdivisions!r}")
        he = tuple(self.half_extents)
        if len(he) != 3 or not all(isinstance(h, (int, float)) and math.isfinite(h) and h > 0 for h in he):
            raise LearningError(f"TemplateConfig.half_extents must be three positive lengths [m], got {self.half_extents!r}")
        object.__setattr__(self, "segments", tuple(int(s) for s in seg))
        object.__setattr__(self, "half_extents", tuple(float(h) for h in he))


def box_grid(segments: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Surface of the cube [-1, 1]^3 on a grid, outward-wound triangles.

    Returns:
      vertices: (V, 3) float64, V = prod(n + 1) - prod(n - 1).
      faces: (F, 3) int64, F = 4 (nx ny + ny nz + nz nx).
    """
    n = np.asarray(segments, dtype=int)
    index: dict[tuple[int, int, int], int] = {}
    verts: list[tuple[int, int, int]] = []

    def vid(p: tuple[int, int, int]) -> int:
        if p not in index:
            index[p] = len(verts)
            verts.append(p)
        return index[p]

    faces: list[tuple[int, int, int]] = []
    for k in range(3):
        for side in (0, 1):
            # (e_u x e_v) = e_k for the cyclic (u, v); swap them for the face with the inward normal.
            u, v = (k + 1) % 3, (k + 2) % 3
            if side == 0:
                u, v = v, u
            for i in range(n[u]):
                for j in range(n[v]):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0, 0, 0]
                        p[k] = side * n[k]
                        p[u], p[v] = i + di, j + dj
                        quad.append(vid((p[0], p[1], p[2])))
                    faces.append((quad[0], quad[1], quad[2]))
                    faces.append((quad[0], quad[2], quad[3]))
    grid = np.asarray(verts, dtype=float)
    vertices = 2.0 * grid / n - 1.0
    return vertices, np.asarray(faces, dtype=np.int64)


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere turned by a fixed rotation so that no vertex has a zero coordinate."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    # A fixed generic rotation (angles in rad, chosen once): moves vertices off the planes.
    rot = trimesh.transformations.euler_matrix(0.1234, 0.2345, 0.3456)[:3, :3]
    return np.asarray(mesh.vertices) @ rot.T, np.asarray(mesh.faces, dtype=np.int64)


def make_template(cfg: TemplateConfig) -> tuple[np.ndarray, np.ndarray]:
    """The template of ``cfg``: vertices (V, 3) [m] float64, faces (F, 3) int64 (outward winding)."""
    if cfg.kind == "box":
        unit, faces = box_grid(cfg.segments)
    else:
        unit, faces = icosphere(cfg.subdivisions)
    vertices = unit * np.asarray(cfg.half_extents)
    if np.abs(unit).min() < 1e-6:
        raise LearningError(f"template {cfg} has a vertex on a coordinate plane; NMR's octant parametrisation needs none")
    return vertices, faces


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) sorted vertex pairs of every mesh edge."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def uniform_laplacian(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """SoftRas' ``LaplacianLoss`` operator: (V, V), L_ii = 1, L_ij = -1 / deg(i) for neighbours."""
    edges = unique_edges(faces)
    lap = np.zeros((n_vertices, n_vertices), dtype=np.float64)
    lap[edges[:, 0], edges[:, 1]] = -1.0
    lap[edges[:, 1], edges[:, 0]] = -1.0
    deg = -lap.sum(1)
    if (deg == 0).any():
        raise LearningError(f"template has {(deg == 0).sum()} isolated vertices; every vertex needs a face")
    lap /= deg[:, None]
    lap[np.arange(n_vertices), np.arange(n_vertices)] = 1.0
    return lap


def edge_quads(faces: np.ndarray) -> np.ndarray:
    """For SoftRas' ``FlattenLoss``: (E, 4) rows (v0, v1, v2, v3), edge v0-v1 and the opposite
    vertices v2, v3 of its two faces. The mesh must be closed and manifold (two faces per edge).

    Departure: SoftRas collects edges from the (0, 1) and (1, 2) face sides only; we use all three
    sides, so every edge of the template is regularised.
    """
    opposite: dict[tuple[int, int], list[int]] = {}
    for f in faces.tolist():
        for a, b, c in ((f[0], f[1], f[2]), (f[1], f[2], f[0]), (f[2], f[0], f[1])):
            opposite.setdefault((min(a, b), max(a, b)), []).append(c)
    bad = [e for e, o in opposite.items() if len(o) != 2]
    if bad:
        raise LearningError(f"template must be closed and manifold (2 faces per edge); edges {bad[:5]} have other counts")
    return np.asarray([(a, b, o[0], o[1]) for (a, b), o in sorted(opposite.items())], dtype=np.int64)
