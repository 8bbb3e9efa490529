"""Datasets (DESIGN §4-5): building a split, reading it back, and the torch view of it.

    from sim.dataset import BuildConfig, SplitReader, ToolTaskDataset
    from sim.dataset.build import build           # the module of that name holds the function
    build(BuildConfig("val", "data"))             # or resume it; data/val/manifest.json at the end
    with SplitReader("data/val") as reader: ...    # specs, labels, images, fingerprint
    ToolTaskDataset("data/val")[0]                 # the learning stack's item (needs torch)

The names below are imported on first use (``toolsynth.lazy``), so that the command line's flags
(``sim.dataset.build.BuildConfig``) load neither torch nor MuJoCo.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolsynth.lazy import lazy_exports

if TYPE_CHECKING:
    from sim.dataset.build import BuildConfig
    from sim.dataset.reader import SplitReader
    from sim.dataset.splits import SPLITS, SplitDef, get_split
    from sim.dataset.torch_data import ToolTaskDataset

_MODULES = {  # module: the names it exports
    "sim.dataset.build": ("BuildConfig",),
    "sim.dataset.reader": ("SplitReader",),
    "sim.dataset.splits": ("SPLITS", "SplitDef", "get_split"),
    "sim.dataset.torch_data": ("ToolTaskDataset",),
}
__all__ = ["SPLITS", "BuildConfig", "SplitDef", "SplitReader", "ToolTaskDataset", "get_split"]
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
