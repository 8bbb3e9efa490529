"""A lazy PyTorch ``Dataset`` over a dataset split, in the form the learning stack expects.

Item (one tool per task, splits ``train`` / ``val`` / ``test-imagination``):
  ``task_image`` float32 (3, 128, 128) in [0, 1];
  ``view_rgb`` float32 (2, 3, S, S) and ``view_sil`` float32 (2, 1, S, S): two distinct random
  views i, j of the 12 (paper §3: an input view and a target view), average-pooled to S;
  ``view_index`` int64 (2,); ``label`` float32 () (1 = feasible); ``scenario`` int64 () (0..4 = A..E);
  ``tool_id`` int64 (); ``index`` int64 ().
With ``test-selection`` (three tools per task) the tool fields gain a leading axis of 3.

Views are drawn from ``default_rng([seed, epoch, index])``: deterministic for a seed and epoch,
new pairs every epoch (``set_epoch``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from models.cameras import IMAGE_SIZE, N_TOOL_VIEWS
from sim.dataset.reader import SplitReader
from sim.errors import SpecError

N_VIEWS = N_TOOL_VIEWS  # appendix A: 12 tool views (index 12 in the store is the top-down view)


def pool(img: np.ndarray, size: int) -> np.ndarray:
    """Average-pools (..., H, W, C) or (..., H, W) images by an integer factor to ``size`` (float32).

    Sums the f x f strided sub-images: several times faster than a reshaped mean on uint8.
    """
    channels = img.ndim >= 3 and img.shape[-1] in (1, 3)
    h = img.shape[-3] if channels else img.shape[-2]
    if h % size:
        raise SpecError(f"image size {h} is not a multiple of the requested size {size}")
    f = h // size
    x = img.astype(np.float32)
    if f == 1:
        return x
    out = np.zeros(img.shape[:-3] + (size, size, img.shape[-1]) if channels else img.shape[:-2] + (size, size),
                   dtype=np.float32)
    for dy in range(f):
        for dx in range(f):
            out += x[..., dy::f, dx::f, :] if channels else x[..., dy::f, dx::f]
    return out * (1.0 / (f * f))


def tool_tensors(rgb: np.ndarray, sil: np.ndarray, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """ψ's inputs from (N, H, W, 3) uint8 tool views and their (N, H, W) silhouettes: (N, 3, size,
    size) RGB in [0, 1] and (N, 1, size, size) coverage, average-pooled to ``size``."""
    rgb = pool(rgb, size) / 255.0
    sil = pool(sil.astype(np.float32), size)
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(0, 3, 1, 2))), torch.from_numpy(sil[:, None])


def task_tensor(image: np.ndarray) -> torch.Tensor:
    """φ's input from (..., H, W, 3) uint8 task images: (..., 3, H, W) in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(np.moveaxis(image.astype(np.float32) / 255.0, -1, -3)))


class ToolTaskDataset(Dataset):
    """Lazy dataset of (task image, two tool views, label) for one split directory."""

    def __init__(self, split_dir: Path | SplitReader, tool_size: int = 64, seed: int = 0,
                 views: tuple[int, int] | None = None) -> None:
        self.reader = split_dir if isinstance(split_dir, SplitReader) else SplitReader(split_dir)
        if IMAGE_SIZE % tool_size:
            raise SpecError(f"tool_size must divide {IMAGE_SIZE}, got {tool_size}")
        if views is not None and not all(0 <= v <= N_VIEWS for v in views):
            raise SpecError(f"views must be indices in [0, {N_VIEWS}], got {views}")
        self.tool_size, self.seed, self.views, self.epoch = tool_size, seed, views, 0

    @property
    def fingerprint(self) -> str:
        """The split's content fingerprint (``toolsynth data info``), recorded with checkpoints."""
        return str(self.reader.manifest["fingerprint"])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.reader)

    def _tool(self, j: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = np.asarray(self.views) if self.views is not None else rng.choice(N_VIEWS, size=2, replace=False)
        rgb, sil = tool_tensors(*self.reader.tool_views(int(j), idx), self.tool_size)
        return {"view_rgb": rgb, "view_sil": sil, "view_index": torch.from_numpy(idx.astype(np.int64)),
                "tool_id": torch.tensor(int(j))}

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} tasks")
        rng = np.random.default_rng([self.seed, self.epoch, i])
        tools = [self._tool(j, rng) for j in self.reader.tool_ids[i]]
        item = {k: (tools[0][k] if len(tools) == 1 else torch.stack([t[k] for t in tools])) for k in tools[0]}
        labels = self.reader.labels[i]
        item.update({
            "task_image": task_tensor(self.reader.task_image(i)),
            "label": torch.tensor(float(labels[0]) if len(labels) == 1 else labels.astype(np.float32)),
            "scenario": torch.tensor(int(self.reader.scenario[i])),
            "index": torch.tensor(i),
        })
        return item
