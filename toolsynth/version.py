"""The code version recorded with every dataset sample and checkpoint."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path


@functools.cache
def code_version() -> str:
    """``<package version>+g<commit>[.dirty]`` inside a git checkout, else the package version."""
    try:
        version = metadata.version("toolsynth")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=5, check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5, check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return version
    if not commit:
        return version
    return f"{version}+g{commit}{'.dirty' if dirty else ''}"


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
