"""Task-tool pairs of a finished dataset split (``sim.dataset``) as validation items.

A pair is one tool of one task: the task, the library tool's spec, its 2D label and, when the
label is feasible, the 2D check's proving pose as stored in the split. ``select_pairs`` takes
the first pairs of each scenario type x 2D label cell in index order, so the same split and
``n`` always give the same pairs. ``parse_task_ref`` reads the ``SPLIT_DIR:INDEX[:SLOT]`` form of
``--task``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.dataset.store import MANIFEST
from sim.specs import SCENARIO_TYPES, Pose, TaskSpec, ToolSpec
from validate.batch import BatchItem
from validate.errors import ConfigError

#: ``--task`` naming a dataset task: ``SPLIT_DIR:INDEX`` or ``SPLIT_DIR:INDEX:SLOT``.
TASK_REF = re.compile(r"^(?P<dir>[^{}]+?):(?P<index>-?\d+)(?::(?P<slot>-?\d+))?$")


@dataclass(frozen=True)
class Pair:
    """One tool of one dataset task.

    Attributes:
      key: ``<split>-<task index, 5 digits>-<slot>``, unique within a split.
      index: task index in the split.
      slot: position of the tool among the task's tools (0 in ``pair`` splits).
      scenario: scenario type ``A``..``E``.
      tool_id: library tool id.
      feasible_2d: the split's label (the 2D check's verdict).
      reason_2d: the 2D check's reason.
      task, tool: the specs.
      pose: the 2D proving pose (None when infeasible).
      clearance_2d: the proving pose's obstacle clearance [m] (capped at 2 cm, ``sim.feasibility``;
        None without obstacles or pose).
    """

    key: str
    index: int
    slot: int
    scenario: str
    tool_id: int
    feasible_2d: bool
    reason_2d: str
    task: TaskSpec
    tool: ToolSpec
    pose: Pose | None
    clearance_2d: float | None = None

    def item(self) -> BatchItem:
        """The batch item: the tool's mesh (tool frame, metres), its exact footprint and the 2D pose."""
        from models.tools import footprint, tool_mesh

        mesh = tool_mesh(self.tool)
        return BatchItem(self.key, self.task, (np.asarray(mesh.vertices), np.asarray(mesh.faces)), self.pose,
                         footprint(self.tool))


def split_dir(data: str | Path, split: str | None = None) -> Path:
    """The split folder: ``data/split``, or ``data`` itself when it holds a manifest and no split is named."""
    root = Path(data)
    if not root.is_dir():
        raise ConfigError(f"--data {str(root)!r} is not a folder")
    if split is not None:
        d = root / split
        if (d / MANIFEST).is_file():
            return d
        if root.name == split and (root / MANIFEST).is_file():
            return root
        found = sorted(p.name for p in root.iterdir() if (p / MANIFEST).is_file())
        raise ConfigError(f"--split {split!r}: {d} holds no finished split ({MANIFEST}); finished splits under "
                          f"{root}: {found or 'none'}")
    if (root / MANIFEST).is_file():
        return root
    found = sorted(p.name for p in root.iterdir() if (p / MANIFEST).is_file())
    raise ConfigError(f"--data {str(root)!r} is not a finished split; name one with --split (finished splits there: "
                      f"{found or 'none'})")


def open_split(path: str | Path):
    """A ``sim.dataset.reader.SplitReader`` of the split folder ``path``."""
    from sim.dataset.reader import SplitReader

    return SplitReader(Path(path))


def pair_at(reader, index: int, slot: int = 0) -> Pair:
    """The pair of task ``index``, tool ``slot`` of an open split."""
    if not 0 <= index < len(reader):
        raise ConfigError(f"{reader.dir}: task index {index} out of range (0..{len(reader) - 1})")
    tool_ids = np.atleast_1d(reader.tool_ids[index])
    if not 0 <= slot < len(tool_ids):
        raise ConfigError(f"{reader.dir}: task {index} has {len(tool_ids)} tool(s); slot {slot} is not one of "
                          f"0..{len(tool_ids) - 1}")
    labels = np.atleast_1d(reader.labels[index])
    verdict = reader.verdicts(index)[slot]
    feasible = bool(labels[slot])
    return Pair(f"{reader.split}-{index:05d}-{slot}", index, slot, SCENARIO_TYPES[int(reader.scenario[index])],
                int(tool_ids[slot]), feasible, verdict.reason, reader.task(index),
                reader.tool_spec(int(tool_ids[slot])), verdict.pose if feasible else None,
                verdict.stats.get("clearance") if feasible else None)


def quotas(n: int, types: str) -> dict[tuple[str, bool], int]:
    """Pairs wanted per (type, 2D label): ``n`` split evenly, the remainder to the first cells."""
    cells = [(t, label) for t in types for label in (True, False)]
    base, extra = divmod(n, len(cells))
    return {cell: base + (k < extra) for k, cell in enumerate(cells)}


def select_pairs(reader, n: int, types: str = "".join(SCENARIO_TYPES)) -> tuple[list[Pair], dict[str, int]]:
    """The first pairs of each type x label cell in index order, ``n`` in all (balanced).

    Returns the pairs (cells in type order, feasible first) and the shortfall per cell
    (``"A/feasible": 3`` when the split had 3 too few), empty when every quota was met.
    """
    unknown = sorted(set(types) - set(SCENARIO_TYPES))
    if unknown or not types or len(set(types)) != len(types):
        raise ConfigError(f"--types must be distinct letters of {''.join(SCENARIO_TYPES)}, got {types!r}")
    if n < 1:
        raise ConfigError(f"--n must be >= 1 pair, got {n}")
    want = quotas(n, types)
    chosen: dict[tuple[str, bool], list[tuple[int, int]]] = {cell: [] for cell in want}
    for i in range(len(reader)):
        t = SCENARIO_TYPES[int(reader.scenario[i])]
        for slot, label in enumerate(np.atleast_1d(reader.labels[i])):
            cell = (t, bool(label))
            if cell in chosen and len(chosen[cell]) < want[cell]:
                chosen[cell].append((i, slot))
        if all(len(chosen[c]) == want[c] for c in want):
            break
    pairs = [pair_at(reader, i, s) for cell in want for i, s in chosen[cell]]
    short = {f"{t}/{'feasible' if lab else 'infeasible'}": want[(t, lab)] - len(chosen[(t, lab)])
             for t, lab in want if len(chosen[(t, lab)]) < want[(t, lab)]}
    return pairs, short


def parse_task_ref(value: str) -> tuple[Path, int, int] | None:
    """``(split dir, index, slot)`` if ``value`` has the form ``SPLIT_DIR:INDEX[:SLOT]``, None if
    it has not (a JSON file or object).

    Raises:
      ConfigError: it has that form but names no finished split, or a negative index or slot.
    """
    m = TASK_REF.match(value)
    if os.path.isfile(value):  # False, not an error, for inline JSON longer than a file name may be
        return None
    if m is None:
        if ":" in value and os.path.isdir(value.split(":", 1)[0]):  # meant as SPLIT_DIR:INDEX[:SLOT]
            raise ConfigError(f"--task {value}: expected SPLIT_DIR:INDEX[:SLOT] with whole numbers for the task "
                              f"index and the tool slot")
        return None
    split = Path(m["dir"])
    if not (split / MANIFEST).is_file():
        inside = sorted(p.parent.name for p in split.glob(f"*/{MANIFEST}")) if split.is_dir() else []
        hint = (f"it is a dataset root; give one of its splits, e.g. {split / inside[0]}:{m['index']}"
                if inside else "no such directory" if not split.exists() else f"it holds no {MANIFEST}")
        raise ConfigError(f"--task {value}: {split} is not a finished dataset split ({hint})")
    if int(m["index"]) < 0 or int(m["slot"] or 0) < 0:
        raise ConfigError(f"--task {value}: the task index and tool slot must be >= 0")
    return split, int(m["index"]), int(m["slot"] or 0)
