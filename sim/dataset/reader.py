"""Reading a finished dataset split: tasks, labels, poses, task images and tool library renders.

Small per-task fields are loaded once; images are read lazily from the HDF5 shards. A process
opens the shards it reads itself: handles a worker inherits (a fork) or receives (a pickle) from
its parent are dropped, so a reader can be handed to DataLoader workers.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Self

import h5py
import numpy as np

from sim.dataset import store
from sim.dataset.splits import SPLITS
from sim.errors import DatasetError
from sim.specs import SCENARIO_TYPES, TaskSpec, ToolSpec, Verdict

SPLIT_NAMES = tuple(SPLITS)


def find_splits(path: Path) -> list[Path]:
    """Split directories under a dataset root, or ``[path]`` if it is one."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such dataset directory")
    if (path / store.MANIFEST).exists() or (path / "build.json").exists():
        return [path]
    found = [path / s for s in SPLIT_NAMES if (path / s).is_dir()]
    if not found:
        raise DatasetError(f"{path}: no dataset split found (expected {store.MANIFEST} or one of "
                           f"{list(SPLIT_NAMES)} as sub-directories)")
    return found


class SplitReader:
    """Random access to one split directory (``<root>/<split>``)."""

    def __init__(self, split_dir: Path) -> None:
        self.dir = Path(split_dir)
        self.manifest = store.read_manifest(self.dir)
        self._handles: dict[str, h5py.File] = {}
        self._pid = os.getpid()  # the process that opened ``_handles``
        tasks = [s for s in self.manifest["shards"] if s["kind"] == "tasks"]
        tools = [s for s in self.manifest["shards"] if s["kind"] == "tools"]
        fields: dict[str, list] = {}
        self._task_loc: list[tuple[str, int]] = []
        for s in tasks:
            arrays, strings = {}, {}
            f = self._open(s["file"])
            with self._reading(s["file"]):
                for name in ("index", "scenario", "tool_ids", "labels", "solvable_with"):
                    arrays[name] = f[name][()]
                for name in ("task", "verdicts", "seed"):
                    strings[name] = [x.decode() if isinstance(x, bytes) else x for x in f[name][()]]
            if len(arrays["index"]) != s["stop"] - s["start"]:
                raise DatasetError(f"{self.dir / s['file']}: {len(arrays['index'])} rows, manifest says "
                                   f"{s['stop'] - s['start']}")
            for k, v in {**arrays, **strings}.items():
                fields.setdefault(k, []).append(v)
            self._task_loc += [(s["file"], r) for r in range(len(arrays["index"]))]
        self.scenario = np.concatenate(fields["scenario"]).astype(np.int64)
        self.tool_ids = np.concatenate(fields["tool_ids"])
        self.labels = np.concatenate(fields["labels"]).astype(np.int64)
        self.solvable_with = np.concatenate(fields["solvable_with"])
        self._task_json = list(itertools.chain.from_iterable(fields["task"]))
        self._verdict_json = list(itertools.chain.from_iterable(fields["verdicts"]))
        self._tool_loc = {}
        self._tool_json: list[str] = []
        for s in tools:
            f = self._open(s["file"])
            with self._reading(s["file"]):
                specs = [x.decode() if isinstance(x, bytes) else x for x in f["spec"][()]]
            for r, j in enumerate(range(s["start"], s["stop"])):
                self._tool_loc[j] = (s["file"], r)
            self._tool_json += specs

    def _open(self, name: str) -> h5py.File:
        if self._pid != os.getpid():  # a forked worker: its parent's handles are not its own
            self._handles, self._pid = {}, os.getpid()
        f = self._handles.get(name)
        if f is None:
            path = self.dir / name
            try:
                f = h5py.File(path, "r")
            except OSError as exc:
                raise DatasetError(f"{path}: cannot open shard ({exc}); the split is corrupt, rebuild it "
                                   "with `toolsynth data build` (it resumes)") from exc
            self._handles[name] = f
        return f

    @contextlib.contextmanager
    def _reading(self, name: str) -> Iterator[None]:
        """Reads from shard ``name`` inside: a field it lacks or a damaged block (h5py: KeyError,
        OSError) raise ``DatasetError`` naming the shard."""
        try:
            yield
        except DatasetError:
            raise
        except (KeyError, OSError, ValueError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{self.dir / name}: unreadable shard content ({type(exc).__name__}: "
                               f"{str(exc).strip(chr(34))[:120]}); the split is corrupt: `toolsynth data info` "
                               f"checks every shard, and removing the bad one and re-running `toolsynth data "
                               f"build` rebuilds it") from exc

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_handles"] = {}  # h5py handles do not cross processes (``_open`` reopens)
        return state

    def __len__(self) -> int:
        return len(self._task_loc)

    @property
    def split(self) -> str:
        return str(self.manifest["split"])

    @property
    def n_tools(self) -> int:
        return len(self._tool_json)

    def task(self, i: int) -> TaskSpec:
        with self._reading(self._task_loc[i][0]):
            return TaskSpec.from_dict(json.loads(self._task_json[i]))

    def verdicts(self, i: int) -> list[Verdict]:
        with self._reading(self._task_loc[i][0]):
            return [Verdict.from_dict(v) for v in json.loads(self._verdict_json[i])]

    def task_image(self, i: int) -> np.ndarray:
        """(128, 128, 3) uint8."""
        name, r = self._task_loc[i]
        with self._reading(name):
            return self._open(name)["task_image"][r]

    def tool_spec(self, j: int) -> ToolSpec:
        if j not in self._tool_loc:
            raise DatasetError(f"{self.dir}: tool id {j} not in the library (0..{self.n_tools - 1})")
        with self._reading(self._tool_loc[j][0]):
            return ToolSpec.from_dict(json.loads(self._tool_json[j]))

    def tool_views(self, j: int, views: list[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(len(views), 128, 128, 3) uint8 RGB and (len(views), 128, 128) bool silhouettes of tool j."""
        if j not in self._tool_loc:
            raise DatasetError(f"{self.dir}: tool id {j} not in the library (0..{self.n_tools - 1})")
        name, r = self._tool_loc[j]
        f = self._open(name)
        idx = np.asarray(views, dtype=int)
        order = np.argsort(idx)
        rgb = np.empty((len(idx), *f["rgb"].shape[2:]), dtype=np.uint8)
        sil = np.empty((len(idx), *f["sil"].shape[2:]), dtype=np.uint8)
        with self._reading(name):
            for k in order:  # h5py reads point selections one chunk each
                rgb[k] = f["rgb"][r, idx[k]]
                sil[k] = f["sil"][r, idx[k]]
        return rgb, sil.astype(bool)

    def counts(self) -> dict[str, Counter]:
        """Per scenario type: how many tools of the tasks are feasible (1) / infeasible (0)."""
        out: dict[str, Counter] = {}
        for s, labels in zip(self.scenario, self.labels):
            c = out.setdefault(SCENARIO_TYPES[s], Counter())
            for lab in np.atleast_1d(labels):
                c[int(lab)] += 1
        return out

    def verify(self) -> str:
        """Recomputes every shard's content digest and returns the fingerprint of the content,
        checked against the manifest's, as is that the shards cover its tasks and tools once each."""
        m, digests = self.manifest, []
        for kind, rows in (("tasks", m["n_tasks"]), ("tools", m["library"])):
            spans = sorted((s["start"], s["stop"]) for s in m["shards"] if s["kind"] == kind)
            if [a for a, _ in spans] != [0, *(b for _, b in spans[:-1])] or (spans[-1][1] if spans else 0) != rows:
                raise DatasetError(f"{self.dir / store.MANIFEST}: its {kind} shards cover {spans}, not rows 0..{rows} "
                                   f"once each; re-run `toolsynth data build` on it")
        for s in m["shards"]:
            d = store.verify_shard(self.dir / s["file"])
            if d != s["digest"]:
                raise DatasetError(f"{self.dir / s['file']}: digest {d[:12]} differs from the manifest's "
                                   f"{s['digest'][:12]}")
            digests.append(d)
        fp = store.fingerprint(self.split, digests)
        if fp != m["fingerprint"]:
            raise DatasetError(f"{self.dir / store.MANIFEST}: fingerprint {m['fingerprint'][:12]} differs from the "
                               f"content's {fp[:12]}; re-run `toolsynth data build` on it")
        return fp

    def close(self) -> None:
        if self._pid == os.getpid():  # a forked worker leaves its parent's handles open
            for f in self._handles.values():
                f.close()
        self._handles.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
