"""The four dataset splits and their sizes (paper appendix A, table 2; DESIGN §4)."""

from __future__ import annotations

from dataclasses import dataclass

from sim.errors import SpecError


@dataclass(frozen=True)
class SplitDef:
    """How a split is made.

    Attributes:
      mode: ``pair`` (one tool per task, labels alternate feasible / infeasible),
        ``selection`` (three tools per task, exactly one feasible) or
        ``imagination`` (one infeasible warm-start tool per task that some library tool solves).
      per_type: default number of tasks of each type (``--n`` is this times the number of types).
      library: default number of unique tools rendered once for the split and shared by its tasks.
    """

    name: str
    split_id: int
    types: tuple[str, ...]
    per_type: int
    mode: str
    library: int

    @property
    def n_default(self) -> int:
        return self.per_type * len(self.types)

    @property
    def tools_per_task(self) -> int:
        return 3 if self.mode == "selection" else 1

    @property
    def unit(self) -> int:
        """``--n`` must be a multiple of this for exact balance per type (and per label in pair mode)."""
        return len(self.types) * (2 if self.mode == "pair" else 1)


SPLITS: dict[str, SplitDef] = {
    # Paper table 2: 4,000 per type A-D for training, 500 per type A-E for validation.
    "train": SplitDef("train", 0, ("A", "B", "C", "D"), 4_000, "pair", 4000),
    "val": SplitDef("val", 1, ("A", "B", "C", "D", "E"), 500, "pair", 1000),
    # Paper table 1: N = 250 per type for both experiments.
    "test-selection": SplitDef("test-selection", 2, ("A", "B", "C", "D", "E"), 250, "selection", 1000),
    "test-imagination": SplitDef("test-imagination", 3, ("A", "B", "C", "D", "E"), 250, "imagination", 1000),
}


def get_split(name: str) -> SplitDef:
    if name not in SPLITS:
        raise SpecError(f"unknown split {name!r}; valid splits are {list(SPLITS)}")
    return SPLITS[name]
