"""Glue for ``toolsynth train``: flags from ``TrainConfig`` (DESIGN §9) and the call into ``train``.

The console script owns the parser; it calls ``add_train_arguments(subparser)`` and then
``train_from_args(namespace, open_split)`` with the dataset loader of ``sim``
(``open_split(data_dir, "train" | "val", tool_size, seed) -> Dataset`` of the batch contract,
``learning.data``: tool views of the model's size, the input views drawn by the seed).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from learning.config import add_arguments, from_args
from learning.train import TrainConfig, train


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """``--data DIR``, ``--tiny`` and one flag per ``TrainConfig`` field (``--out``, ``--variant``, ...)."""
    parser.add_argument("--data", type=Path, required=True, help="dataset directory (train and val splits)")
    parser.add_argument("--tiny", action="store_true", help="start from TrainConfig.tiny (smoke runs, tests)")
    add_arguments(parser, TrainConfig)


def config_from_args(ns: argparse.Namespace) -> TrainConfig:
    """The ``TrainConfig`` of parsed flags (over ``TrainConfig.tiny`` with ``--tiny``)."""
    base = TrainConfig.tiny(ns.out or "runs/tiny") if getattr(ns, "tiny", False) else TrainConfig()
    return from_args(TrainConfig, ns, base)


def train_from_args(ns: argparse.Namespace, open_split: Callable[[Path, str, int, int], Dataset]) -> dict[str, Any]:
    """Runs ``train`` for parsed flags, logging its progress (INFO) to stderr. The training views are
    drawn by ``--seed``; the validation views are the same for every seed (seed 0), so that
    runs of different seeds are scored on the same pairs.

    The ``learning`` logger is raised to INFO itself: importing dm_control logs through absl,
    which calls ``logging.basicConfig()`` with the WARNING default, so a later ``basicConfig``
    without ``force=True`` changes nothing and the progress lines would be dropped.
    """
    if not logging.getLogger().handlers:
        logging.basicConfig(format="%(asctime)s %(name)s %(message)s")
    logger = logging.getLogger("learning")
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    cfg = config_from_args(ns)
    size = cfg.model.view_size
    return train(cfg, open_split(ns.data, "train", size, cfg.seed), open_split(ns.data, "val", size, 0))
