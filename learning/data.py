"""Batches for training: a resumable, step-indexed sampler, the batch contract and a fingerprint.

Dataset items (the ``sim`` dataset contract) are dicts of tensors:
  task_image float32 (3, 128, 128) in [0, 1]; view_rgb float32 (2, 3, S, S) and view_sil
  float32 (2, 1, S, S) for two tool views i, j; view_index int64 (2,) into the 13 cameras;
  label float32 () 1 = feasible; scenario int64 () the index in sim.specs.SCENARIO_TYPES (0 = A).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Mapping

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, Sampler

from learning.errors import LearningError

BATCH_KEYS = ("task_image", "view_rgb", "view_sil", "view_index", "label", "scenario")


class StepBatchSampler(Sampler[list[tuple[int, int]]]):
    """Batches of (epoch, index) keys as a pure function of (seed, step): epoch e is a
    permutation seeded by (seed, e) and step s takes positions s B .. s B + B - 1 of the
    concatenated epochs, so a run resumed at step s sees exactly the batches an uninterrupted
    run would have seen. Read the keys through ``EpochIndexed``.
    """

    def __init__(self, n_items: int, batch_size: int, seed: int, start_step: int, stop_step: int) -> None:
        if n_items < 1:
            raise LearningError("the training set is empty; expected at least one item")
        self.n, self.batch_size, self.seed = n_items, batch_size, seed
        self.start, self.stop = start_step, stop_step
        self._perm: dict[int, np.ndarray] = {}

    def _permutation(self, epoch: int) -> np.ndarray:
        if epoch not in self._perm:
            self._perm = {epoch: np.random.default_rng([self.seed, epoch]).permutation(self.n)}
        return self._perm[epoch]

    def batch(self, step: int) -> list[tuple[int, int]]:
        """The (epoch, index) keys of ``step``."""
        pos = np.arange(step * self.batch_size, (step + 1) * self.batch_size)
        return [(int(p // self.n), int(self._permutation(int(p // self.n))[p % self.n])) for p in pos]

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for s in range(self.start, self.stop):
            yield self.batch(s)

    def __len__(self) -> int:
        return max(0, self.stop - self.start)


class EpochIndexed(Dataset):
    """Reads ``dataset[i]`` for a key (epoch, i), first calling ``dataset.set_epoch(epoch)`` when
    the dataset has it (the sim dataset draws each item's two views per epoch). The call runs
    where the item is read, so it also reaches the dataset's copies in DataLoader workers."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self._set_epoch = getattr(dataset, "set_epoch", None)

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> Mapping[str, Tensor]:
        epoch, i = key
        if self._set_epoch is not None:
            self._set_epoch(epoch)
        return self.dataset[i]


def check_dataset(dataset: Dataset, view_size: int, where: str = "dataset") -> None:
    """Raises LearningError if a dataset is empty or its first item does not follow the batch
    contract; ``where`` names the dataset in the message (e.g. ``train split``)."""
    if len(dataset) == 0:  # type: ignore[arg-type]
        raise LearningError(f"{where} holds no items; build it with toolsynth data build")
    item = dataset[0]
    missing = [k for k in BATCH_KEYS if k not in item]
    if missing:
        raise LearningError(f"{where} items must have keys {list(BATCH_KEYS)}; missing {missing}, got {sorted(item)}")
    s = view_size
    shapes = {"task_image": (3, 128, 128), "view_rgb": (2, 3, s, s), "view_sil": (2, 1, s, s), "view_index": (2,),
              "label": (), "scenario": ()}
    for k, shape in shapes.items():
        got = tuple(torch.as_tensor(item[k]).shape)
        if got != shape:
            raise LearningError(f"{where} item {k!r} must have shape {shape} (the model's view size {s}), got {got}")


def to_device(batch: Mapping[str, Tensor], device: torch.device) -> dict[str, Tensor]:
    non_blocking = device.type == "cuda"
    return {k: torch.as_tensor(batch[k]).to(device, non_blocking=non_blocking) for k in BATCH_KEYS}


def data_fingerprint(dataset: Dataset) -> str:
    """The dataset's own ``fingerprint`` attribute (a str) when it has one; otherwise a hash of
    its length and of the task images, labels and scenarios of a few items (the tool views are
    left out: datasets draw them at random)."""
    fp = getattr(dataset, "fingerprint", None)
    if isinstance(fp, str) and fp:
        return fp
    n = len(dataset)  # type: ignore[arg-type]
    h = hashlib.sha256(f"n={n}".encode())
    for i in sorted({0, n // 2, n - 1} if n else set()):
        item = dataset[i]
        for k in ("task_image", "label", "scenario"):
            h.update(k.encode())
            h.update(np.ascontiguousarray(torch.as_tensor(item[k]).cpu().numpy()).tobytes())
    return f"sha256:{h.hexdigest()[:16]}"


def evenly_spaced(n_items: int, limit: int) -> list[int]:
    """``limit`` indices spread over ``range(n_items)`` (all when limit is 0 or >= n_items)."""
    if limit <= 0 or limit >= n_items:
        return list(range(n_items))
    return np.linspace(0, n_items - 1, limit).round().astype(int).tolist()


def stratified(groups: np.ndarray, limit: int) -> list[int]:
    """``limit`` indices with every group (e.g. scenario type x label) as equally represented as
    ``limit`` allows, spread evenly within each group; all when limit is 0 or >= len(groups).
    (Evenly spaced indices alone are not balanced when items cycle through the groups: a stride
    of 2.5 over the A-E cycle of the validation split never picks C.)"""
    groups = np.asarray(groups)
    if limit <= 0 or limit >= len(groups):
        return list(range(len(groups)))
    members = [np.nonzero(groups == g)[0] for g in np.unique(groups)]
    quota = np.full(len(members), limit // len(members))
    quota[: limit % len(members)] += 1
    out: list[int] = []
    for m, q in zip(members, quota):
        if q:  # evenly_spaced reads 0 as all
            out += [int(m[k]) for k in evenly_spaced(len(m), int(min(q, len(m))))]
    return sorted(out)


def balanced_items(dataset: Dataset, limit: int) -> list[int]:
    """``limit`` indices of ``dataset`` stratified over type x label (``stratified``), evenly spaced for a
    dataset without a split reader; all when limit is 0."""
    groups = item_groups(dataset)
    if groups is None:
        return evenly_spaced(len(dataset), limit)  # type: ignore[arg-type]
    return stratified(groups, limit)


def item_labels(reader) -> np.ndarray:
    """(N,) int64 label of every item of a split reader (its first tool's), without loading the items."""
    return np.asarray(reader.labels).reshape(len(reader), -1)[:, 0].astype(np.int64)


def item_groups(dataset: Dataset) -> np.ndarray | None:
    """scenario x label of every item of a sim split dataset, read without loading the items
    (None for a dataset without a split reader)."""
    reader = getattr(dataset, "reader", None)
    if reader is None:
        return None
    return np.asarray(reader.scenario) * 2 + item_labels(reader)
