"""The code version recorded with every dataset sample and checkpoint."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path


@functools.cache
def code_version() -> str:
    """``<package version>+g<commit>[.dirty]`` inside a git checkout; elsewhere (an installed copy,
    a tree copied without its git metadata) ``<package version>+src.<source digest>``, the first
    12 hex digits of ``source_digest``, so that a run still names the code that made it."""
    try:
        version = metadata.version("toolsynth")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    described = git_describe(Path(__file__).resolve().parent.parent)
    return f"{version}+{described}" if described else f"{version}+src.{source_digest()[:12]}"


def git_describe(root: Path) -> str | None:
    """``g<commit>[.dirty]`` of the git checkout at ``root``, or None where there is none (or no git)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=5, check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5, check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"g{commit}{'.dirty' if dirty else ''}" if commit else None


#: The packages whose code makes the results (``source_digest``).
SOURCE_PACKAGES = ("toolsynth", "sim", "models", "learning", "validate")


@functools.cache
def source_digest() -> str:
    """SHA-256 of the project's Python sources as they are now, committed or not: two runs with
    the same digest ran the same code (``code_version`` says only the commit and whether the
    tree was dirty)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in sorted(f for package in SOURCE_PACKAGES for f in (root / package).rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


#: The libraries whose versions ``toolsynth doctor`` prints and a resumed evaluation must share.
LIBRARIES = ("mujoco", "dm-control", "torch", "numpy", "coacd", "mink", "trimesh", "shapely", "h5py")


def library_versions() -> dict[str, str | None]:
    """{library: installed version, or None where it is not installed} of ``LIBRARIES``."""
    out: dict[str, str | None] = {}
    for pkg in LIBRARIES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out
