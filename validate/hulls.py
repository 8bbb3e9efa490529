"""Convex decomposition of a tool mesh with CoACD (Wei et al., SIGGRAPH 2022), cached on disk.

MuJoCo collides mesh geoms through their convex hulls, so a hook must be split into convex
parts or its inner corner would be filled in. The cache key is the SHA-256 of the repaired
mesh's vertices and faces, the CoACD parameters and the package version, so a hit needs only a
hash and one small ``.npz`` read.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import trimesh

from sim.dataset.store import atomic_path
from validate.errors import ConfigError, MeshError
from validate.intake import ToolMesh

#: Default cache folder; ``TOOLSYNTH_CACHE`` overrides the parent ``~/.cache/toolsynth``.
DEFAULT_CACHE = Path(os.environ.get("TOOLSYNTH_CACHE", Path.home() / ".cache" / "toolsynth")) / "coacd"
PREPROCESS_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class HullConfig:
    """CoACD parameters and the cache location.

    Defaults are tuned for speed on tool meshes (measured on the 2-core machine): CoACD's own
    defaults (threshold 0.05, resolution 2000, 150 MCTS iterations of 20 nodes, depth 3) took
    0.28 s on an extruded hook and 4.3 s on a noisy 13,500-face hook; these settings took 0.12 s
    and 1.1 s and still split the hook at its inner corner (two parts). See
    ``benchmarks/bench_validate.py`` for the per-tool numbers.

    Attributes:
      threshold: CoACD concavity threshold (0.01 to 1); larger gives fewer, coarser parts.
      max_hulls: upper bound on parts (-1: none); extra parts are merged by CoACD.
      resolution: CoACD sampling resolution for the concavity metric.
      mcts_iterations, mcts_nodes, mcts_max_depth: CoACD's tree search budget.
      preprocess: CoACD's manifold remeshing: "auto" remeshes only non-manifold input.
      preprocess_resolution: voxel resolution of that remeshing over the mesh's largest extent.
        Remeshing thickens a part by about half a voxel per side: at 80 a 0.6 m tool gets 7.5 mm
        voxels and a 2 cm bar comes out ~1.4x its volume (2.5 s); 160 gives 1.17x in 6 s.
      max_hull_vertices: vertices per hull kept by CoACD (MuJoCo allows many; fewer is faster).
      min_hull_volume: hulls below this volume [m^3] are dropped (slivers make MuJoCo's inertia
        computation fail); 1e-8 m^3 is a 2 mm cube.
      cache_dir: folder of the ``.npz`` cache, or None to disable caching.
      seed: CoACD's random seed (fixed for reproducible hulls).
    """

    threshold: float = 0.08
    max_hulls: int = 16
    resolution: int = 1000
    mcts_iterations: int = 50
    mcts_nodes: int = 10
    mcts_max_depth: int = 2
    preprocess: str = "auto"
    preprocess_resolution: int = 80
    max_hull_vertices: int = 64
    min_hull_volume: float = 1e-8
    cache_dir: str | None = str(DEFAULT_CACHE)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.01 <= self.threshold <= 1.0:
            raise ConfigError(f"HullConfig.threshold must be in [0.01, 1] (CoACD), got {self.threshold}")
        if self.preprocess not in PREPROCESS_MODES:
            raise ConfigError(f"HullConfig.preprocess must be one of {list(PREPROCESS_MODES)}, got {self.preprocess!r}")
        if self.max_hulls == 0 or self.max_hulls < -1:
            raise ConfigError(f"HullConfig.max_hulls must be -1 (no limit) or positive, got {self.max_hulls}")
        for name in ("resolution", "mcts_iterations", "mcts_nodes", "mcts_max_depth", "preprocess_resolution"):
            if getattr(self, name) < 1:
                raise ConfigError(f"HullConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.max_hull_vertices < 4:
            raise ConfigError(f"HullConfig.max_hull_vertices must be >= 4, got {self.max_hull_vertices}")
        if self.min_hull_volume < 0:
            raise ConfigError(f"HullConfig.min_hull_volume must be >= 0 [m^3], got {self.min_hull_volume}")


@dataclass(frozen=True)
class Hulls:
    """Convex parts of a tool in the tool frame [m].

    Attributes:
      parts: one (V_i, 3) float array of hull vertices per part (MuJoCo re-hulls them).
      key: the cache key (SHA-256 hex).
      cached: whether they came from the cache.
    """

    parts: tuple[np.ndarray, ...]
    key: str
    cached: bool = False

    @property
    def volume(self) -> float:
        """Sum of the parts' volumes [m^3]."""
        return float(sum(trimesh.convex.convex_hull(p).volume for p in self.parts))


#: Version of what ``_decompose`` does with CoACD's parts (which it drops), in every cache key:
#: raise it when that changes, so no cached decomposition of the old code is read.
CACHE_FORMAT = 1


def mesh_key(mesh: trimesh.Trimesh, cfg: HullConfig) -> str:
    """SHA-256 of the mesh content and every parameter that changes the decomposition."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    params = {k: v for k, v in asdict(cfg).items() if k != "cache_dir"}
    params["coacd"], params["format"] = _coacd_version(), CACHE_FORMAT
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def convex_hulls(tool: ToolMesh, cfg: HullConfig = HullConfig()) -> Hulls:
    """The convex parts of ``tool``, from the cache when present, else from CoACD."""
    key = mesh_key(tool.mesh, cfg)
    path = None if cfg.cache_dir is None else Path(cfg.cache_dir) / key[:2] / f"{key}.npz"
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                parts = tuple(z[f"p{i}"] for i in range(int(z["n"])))
            return Hulls(parts, key, cached=True)
        except Exception:  # noqa: BLE001, S110 - a truncated or foreign file: recompute and overwrite it
            pass
    parts = _decompose(tool, cfg)
    if path is not None:
        _atomic_save(path, parts)
    return Hulls(parts, key, cached=False)


def _decompose(tool: ToolMesh, cfg: HullConfig) -> tuple[np.ndarray, ...]:
    import coacd

    coacd.set_log_level("error")
    mesh = tool.mesh
    # "auto" lets CoACD test manifoldness itself; a mesh intake already knows to be non-manifold
    # is always remeshed, since CoACD's own test misses open boundaries after hole filling.
    preprocess = "on" if (cfg.preprocess == "auto" and not tool.manifold) else cfg.preprocess
    try:
        result = coacd.run_coacd(
            coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)),
            threshold=cfg.threshold, max_convex_hull=cfg.max_hulls, preprocess_mode=preprocess,
            preprocess_resolution=cfg.preprocess_resolution, resolution=cfg.resolution,
            mcts_nodes=cfg.mcts_nodes, mcts_iterations=cfg.mcts_iterations, mcts_max_depth=cfg.mcts_max_depth,
            max_ch_vertex=cfg.max_hull_vertices, seed=cfg.seed,
        )
    except Exception as exc:  # ctypes / CoACD failures surface as assorted exception types
        raise MeshError(f"CoACD failed on a mesh of {len(mesh.vertices)} vertices: {exc}") from exc
    parts = []
    for vertices, _faces in result:
        v = np.asarray(vertices, dtype=np.float64)
        if len(v) < 4 or not np.isfinite(v).all():
            continue
        try:
            volume = trimesh.convex.convex_hull(v).volume
        except Exception:  # noqa: BLE001, S112 - flat part: qhull cannot hull it
            continue
        if volume >= cfg.min_hull_volume:
            parts.append(v)
    if not parts:
        raise MeshError(f"CoACD returned {len(result)} parts but none has a volume >= "
                        f"HullConfig.min_hull_volume = {cfg.min_hull_volume} m^3: the mesh, "
                        f"{np.round(mesh.extents, 4).tolist()} m across, is too small or too thin for a solid part")
    return tuple(parts)


def _atomic_save(path: Path, parts: tuple[np.ndarray, ...]) -> None:
    """Writes the parts to ``path`` via a temporary file, so parallel workers never read half a file."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, n=len(parts), **{f"p{i}": p for i, p in enumerate(parts)})
    except OSError:
        pass  # a read-only or full cache only costs speed


def _coacd_version() -> str:
    try:
        return metadata.version("coacd")
    except metadata.PackageNotFoundError:
        return "unknown"
