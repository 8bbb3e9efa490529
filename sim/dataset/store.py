"""On-disk format of a dataset split: HDF5 shards plus a JSON manifest, written atomically.

A split directory holds ``tools-NNNN.h5`` (the rendered tool library), ``tasks-NNNN.h5``
(tasks, labels, proving poses, task images) and, once every shard is complete,
``manifest.json``. Every file is written to ``<name>.tmp`` and renamed into place, so a
killed build leaves either a complete file or a ``.tmp`` that the next build deletes; a split
without a manifest is never taken for a finished one.

Each shard carries a content digest (SHA-256 over its arrays and strings in a fixed order);
the dataset fingerprint is the digest of the shard digests. Neither includes the code version
or any timestamp, so equal content in equal shards gives an equal fingerprint (the same rows cut
into shards of another size give another one).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sim.errors import DatasetError

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
_STR = h5py.string_dtype()


def content_digest(arrays: dict[str, np.ndarray], strings: dict[str, list[str]]) -> str:
    """SHA-256 over arrays (name, dtype, shape, bytes) and string lists, in sorted name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}".encode())
        h.update(a.tobytes())
    for name in sorted(strings):
        h.update(f"{name}|{len(strings[name])}".encode())
        for s in strings[name]:
            h.update(s.encode())
            h.update(b"\0")
    return h.hexdigest()


def write_shard(path: Path, arrays: dict[str, np.ndarray], strings: dict[str, list[str]],
                attrs: dict[str, Any], chunks: dict[str, tuple[int, ...]] | None = None) -> str:
    """Writes one shard atomically (``atomic_path``) and returns its content digest."""
    digest = content_digest(arrays, strings)
    chunks = chunks or {}
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for name, a in arrays.items():
            big = a.nbytes > 1 << 16
            f.create_dataset(name, data=a, chunks=chunks.get(name, True) if big else None,
                             compression="gzip" if big else None, compression_opts=4 if big else None,
                             shuffle=big)
        for name, s in strings.items():
            f.create_dataset(name, data=np.array(s, dtype=object), dtype=_STR)
        for k, v in attrs.items():
            f.attrs[k] = v
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["digest"] = digest
        f.attrs["rows"] = len(next(iter(arrays.values()))) if arrays else 0
        f.attrs["complete"] = True
    return digest


def read_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict[str, list[str]]]:
    """All arrays and string lists of a shard (raises DatasetError naming the file if unreadable)."""
    try:
        with h5py.File(path, "r") as f:
            arrays, strings = {}, {}
            for name, ds in f.items():
                if h5py.check_string_dtype(ds.dtype) is not None:
                    strings[name] = [s.decode() if isinstance(s, bytes) else s for s in ds[()]]
                else:
                    arrays[name] = ds[()]
            return arrays, strings
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read shard ({exc}); delete it and re-run `toolsynth data build`") from exc


def shard_status(path: Path, rows: int) -> str | None:
    """None if ``path`` is a complete shard of ``rows`` rows, else why not (for resume)."""
    if not path.exists():
        return "missing"
    try:
        with h5py.File(path, "r") as f:
            if not f.attrs.get("complete", False):
                return "incomplete"
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                return f"format version {f.attrs.get('format_version')} != {FORMAT_VERSION}"
            if int(f.attrs.get("rows", -1)) != rows:
                return f"{f.attrs.get('rows')} rows, expected {rows}"
    except OSError as exc:
        return f"unreadable ({exc})"
    return None


def verify_shard(path: Path) -> str:
    """Recomputes the shard's content digest; raises DatasetError if it does not match the stored one."""
    arrays, strings = read_arrays(path)
    digest = content_digest(arrays, strings)
    with h5py.File(path, "r") as f:
        stored = f.attrs.get("digest")
    if stored != digest:
        raise DatasetError(f"{path}: content digest {digest[:12]} does not match the stored {str(stored)[:12]}; "
                           "the file is corrupt")
    return digest


def fingerprint(split: str, digests: list[str]) -> str:
    h = hashlib.sha256(f"toolsynth-dataset|{FORMAT_VERSION}|{split}".encode())
    for d in digests:
        h.update(d.encode())
    return h.hexdigest()


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, ±inf) as None (null): strict JSON has none (a
    rate over no instances, an IK error never measured), and other readers than Python's refuse
    them. Tuples become lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer to fill (a figure, a video, a mesh, a
    checkpoint); when the block ends without an error the file is flushed to disk and renamed onto
    ``path``, so a crash leaves the old file or the new one, never a part; otherwise it is deleted.
    The temporary name keeps ``path``'s suffix, from which writers such as ``savefig``, imageio and
    trimesh take the format, and starts with a dot: readers glob outputs as ``[!.]*.pt`` or by
    their numbered names, so a temporary left by a kill is never read as one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` atomically (``atomic_path``)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend: figures for files, no display needed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int) -> Path:
    """Writes a matplotlib figure through ``atomic_path`` and closes it, whether or not it was written."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, sort_keys: bool = False) -> None:
    """Writes ``obj`` as indented strict JSON (``json_safe``) to ``path`` atomically (``write_text``)."""
    write_text(path, json.dumps(json_safe(obj), indent=2, sort_keys=sort_keys, allow_nan=False) + "\n")


#: A manifest's fields that readers rely on, with their JSON types.
MANIFEST_FIELDS = {"format_version": int, "split": str, "shards": list, "n_tasks": int, "library": int,
                   "fingerprint": str, "mode": str, "tools_per_task": int}
SHARD_KINDS = ("tasks", "tools")


def read_manifest(split_dir: Path) -> dict[str, Any]:
    """The manifest of a finished split; the error for a folder that is not one says what it is."""
    split_dir = Path(split_dir)
    path = split_dir / MANIFEST
    if not path.exists():
        raise DatasetError(f"{split_dir}: {_not_a_split(split_dir)}")
    try:
        m = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable or corrupt JSON ({exc}); re-run `toolsynth data build` on it") from exc
    if not isinstance(m, dict):
        raise DatasetError(f"{path}: expected a JSON object, got {type(m).__name__}; re-run `toolsynth data build`")
    for key, kind in MANIFEST_FIELDS.items():
        if key not in m:
            raise DatasetError(f"{path}: missing field {key!r}")
        if not isinstance(m[key], kind) or isinstance(m[key], bool):
            raise DatasetError(f"{path}: field {key!r} must be {kind.__name__}, got {type(m[key]).__name__}")
    if m["format_version"] != FORMAT_VERSION:
        raise DatasetError(f"{path}: format_version {m['format_version']}, this code reads {FORMAT_VERSION}")
    for k, shard in enumerate(m["shards"]):
        if not (isinstance(shard, dict) and isinstance(shard.get("file"), str) and shard.get("kind") in SHARD_KINDS
                and all(isinstance(shard.get(f), int) for f in ("start", "stop"))):
            raise DatasetError(f"{path}: shards[{k}] must be an object with file, kind (one of {list(SHARD_KINDS)}), "
                               f"start and stop, got {str(shard)[:80]}")
    if not any(s["kind"] == "tasks" for s in m["shards"]):
        raise DatasetError(f"{path}: lists no task shards; re-run `toolsynth data build` on it")
    return m


def _not_a_split(d: Path) -> str:
    """Why ``d`` is not a finished split: a dataset root (a split's parent) or a split given where
    a root was expected (``<split>/<split>``), a missing folder, or an unfinished build."""
    inside = sorted(p.parent.name for p in d.glob(f"*/{MANIFEST}")) if d.is_dir() else []
    if inside:
        return f"a dataset root, not a split; give one of its splits ({', '.join(inside)}), e.g. {d / inside[0]}"
    if (d.parent / MANIFEST).is_file():
        return (f"no such split: {d.parent} is itself a finished split; give it where a split is asked for "
                f"(imagine --data, validate --task SPLIT_DIR:INDEX), or the dataset root above it "
                f"({d.parent.parent}) where a root is (train, eval, harden --data)")
    if not d.exists():
        return "no such directory"
    return (f"no {MANIFEST}; this is not a finished dataset split (build it with `toolsynth data build`, which "
            "resumes an interrupted build)")
