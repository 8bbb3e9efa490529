"""Mesh intake: any tool mesh (a trimesh, an OBJ/STL/PLY path, or vertices and faces) to a checked,
repaired ``trimesh.Trimesh`` in the tool frame [m].

The tool frame is that of ``models.tools``: the tool lies flat (thickness along z), its top-down
footprint is in the xy plane, and a ``Pose`` maps tool-frame xy to the world. Repair uses trimesh
only (merge duplicate vertices, drop degenerate and duplicate faces and unreferenced vertices,
fill small holes, make the winding consistent); a mesh that is still not watertight is marked
``manifold=False`` so the decomposition (``validate.hulls``) remeshes it, if allowed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from validate.errors import ConfigError, MeshError

#: File types trimesh reads that can hold a triangle mesh.
MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


@dataclass(frozen=True)
class IntakeConfig:
    """Limits on an accepted tool mesh.

    Attributes:
      min_extent: smallest accepted bounding-box side [m]; flatter meshes enclose no volume. The
        thinnest generated tool is 15 mm thick (``sim.specs``), so 1 mm leaves a wide margin.
      max_extent: largest accepted bounding-box side [m]; a mesh in millimetres fails here.
        Generated tools are at most 0.7 m (``sim.specs.MAX_TOOL_EXTENT``).
      allow_non_manifold: accept a mesh that is still not watertight after repair (the
        decomposition then remeshes it); False rejects it with a ``MeshError``.
      max_faces: largest accepted face count (decomposition time grows with it).
    """

    min_extent: float = 1e-3
    max_extent: float = 1.5
    allow_non_manifold: bool = True
    max_faces: int = 200_000

    def __post_init__(self) -> None:
        if not 0 < self.min_extent < self.max_extent:
            raise ConfigError(f"IntakeConfig needs 0 < min_extent < max_extent [m], got "
                              f"{self.min_extent} and {self.max_extent}")
        if self.max_faces < 4:
            raise ConfigError(f"IntakeConfig.max_faces must be >= 4, got {self.max_faces}")


@dataclass(frozen=True)
class ToolMesh:
    """A repaired tool mesh and what the repair found.

    Attributes:
      mesh: the repaired mesh in the tool frame [m].
      manifold: watertight with consistent winding after repair.
      repairs: the repair steps that changed something (for reports).
    """

    mesh: trimesh.Trimesh
    manifold: bool
    repairs: tuple[str, ...] = ()


def load_mesh(source: Any) -> trimesh.Trimesh:
    """Reads ``source`` into a trimesh without processing it.

    ``source`` is a ``trimesh.Trimesh``, a path to a mesh file (one of ``MESH_SUFFIXES``), a
    ``(vertices, faces)`` pair, or any object with ``vertices`` (V, 3) and ``faces`` (F, 3).
    """
    if isinstance(source, trimesh.Trimesh):
        return trimesh.Trimesh(np.asarray(source.vertices), np.asarray(source.faces), process=False)
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if not os.path.isfile(path):
            raise MeshError(f"mesh file {path!r} " + ("is a directory; give a mesh file in it" if os.path.isdir(path)
                                                       else "does not exist"))
        if not path.lower().endswith(MESH_SUFFIXES):
            raise MeshError(f"mesh file {path!r} has an unknown type; expected one of {list(MESH_SUFFIXES)}")
        try:
            loaded = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise MeshError(f"could not read mesh file {path!r}: {exc}") from exc
        if not isinstance(loaded, trimesh.Trimesh):
            raise MeshError(f"mesh file {path!r} holds no triangle mesh (got {type(loaded).__name__})")
        if len(loaded.faces) == 0:  # trimesh reads text it does not understand as an empty mesh
            raise MeshError(f"mesh file {path!r} holds no triangle faces that trimesh could read; expected a closed "
                            f"triangle mesh in one of {list(MESH_SUFFIXES)}")
        return loaded
    if isinstance(source, tuple) and len(source) == 2:
        vertices, faces = source
    elif hasattr(source, "vertices") and hasattr(source, "faces"):
        vertices, faces = source.vertices, source.faces
    else:
        raise MeshError(f"expected a trimesh.Trimesh, a mesh file path, a (vertices, faces) pair or an object "
                        f"with vertices and faces, got {type(source).__name__}")
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1:] != (3,) or f.ndim != 2 or f.shape[1:] != (3,):
        raise MeshError(f"expected vertices (V, 3) and triangle faces (F, 3), got {v.shape} and {f.shape}")
    return trimesh.Trimesh(v, f.astype(np.int64), process=False)


def intake(source: Any, cfg: IntakeConfig = IntakeConfig()) -> ToolMesh:
    """Loads, checks and repairs a tool mesh; raises ``MeshError`` naming what is wrong (and the
    file, for a path)."""
    mesh = load_mesh(source)
    try:
        return _checked(mesh, cfg)
    except MeshError as exc:
        if isinstance(source, (str, os.PathLike)):
            raise MeshError(f"mesh file {os.fspath(source)!r}: {exc}") from None
        raise


def _checked(mesh: trimesh.Trimesh, cfg: IntakeConfig) -> ToolMesh:
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces)
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"tool mesh is empty: {len(v)} vertices and {len(f)} faces; expected a closed triangle mesh")
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshError(f"tool mesh has {bad} of {len(v)} vertices with NaN or infinite coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"tool mesh faces index vertices {f.min()}..{f.max()}, but there are only {len(v)}")
    if len(f) > cfg.max_faces:
        raise MeshError(f"tool mesh has {len(f)} faces, more than IntakeConfig.max_faces = {cfg.max_faces}")

    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by a flat mesh's zero volume
        return _repair(mesh, cfg)


def _repair(mesh: trimesh.Trimesh, cfg: IntakeConfig) -> ToolMesh:
    repairs: list[str] = []
    n_v, n_f = len(mesh.vertices), len(mesh.faces)
    mesh.merge_vertices()
    if len(mesh.vertices) < n_v:
        repairs.append(f"merged {n_v - len(mesh.vertices)} duplicate vertices")
    keep = mesh.nondegenerate_faces() & _first_occurrence(mesh.faces)
    if not keep.all():
        mesh.update_faces(keep)
        repairs.append(f"dropped {int((~keep).sum())} degenerate or duplicate faces")
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshError(f"tool mesh has no non-degenerate faces left of its {n_f}; every face has zero area")
    if not mesh.is_watertight and mesh.fill_holes():
        repairs.append("filled holes")
    if not mesh.is_winding_consistent or mesh.volume < 0:
        trimesh.repair.fix_normals(mesh)
        repairs.append("fixed normals")

    extent = mesh.bounds[1] - mesh.bounds[0]
    if extent.max() > cfg.max_extent:
        raise MeshError(f"tool mesh is {extent.max():.3f} m across, above IntakeConfig.max_extent = "
                        f"{cfg.max_extent} m; meshes are expected in metres")
    hull_volume = _hull_volume(mesh)
    if extent.min() < cfg.min_extent or hull_volume < cfg.min_extent ** 3:
        raise MeshError(f"tool mesh is degenerate: bounding box {np.round(extent, 4).tolist()} m and convex hull "
                        f"volume {hull_volume:.2e} m^3; expected a solid at least {cfg.min_extent} m in every "
                        f"direction")
    manifold = bool(mesh.is_watertight and mesh.is_winding_consistent)
    if not manifold and not cfg.allow_non_manifold:
        n_bad = _non_manifold_edges(mesh)
        raise MeshError(f"tool mesh is not watertight after repair ({n_bad} edges not shared by exactly two "
                        f"faces); set IntakeConfig.allow_non_manifold=True to remesh it")
    return ToolMesh(mesh, manifold, tuple(repairs))


def _first_occurrence(faces: np.ndarray) -> np.ndarray:
    """(F,) bool: True for the first of each set of faces with the same vertices."""
    keep = np.zeros(len(faces), dtype=bool)
    keep[trimesh.grouping.unique_rows(np.sort(faces, axis=1))[0]] = True
    return keep


def _hull_volume(mesh: trimesh.Trimesh) -> float:
    try:
        return float(mesh.convex_hull.volume)
    except Exception:  # noqa: BLE001 - qhull fails on flat or collinear point sets
        return 0.0


def _non_manifold_edges(mesh: trimesh.Trimesh) -> int:
    counts = np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique))
    return int((counts != 2).sum())
