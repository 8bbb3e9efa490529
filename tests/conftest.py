"""Test-suite set-up: the headless GL backend (before anything imports mujoco) and shared fixtures."""

import os
import signal

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is imported (see toolsynth/cli.py)

from sim import gl
from sim.dataset.splits import SPLITS

gl.configure()

#: A small build of every split: 40-tool libraries, tiny shards (so resume has shards to skip),
#: a few exactly balanced rounds of each split's types (8, 10, 15 and 10 tasks for A-D / A-E).
SMALL = {"library": 40, "shard_size": 4, "tool_shard_size": 10}
SMALL_SIZES = {s: k * SPLITS[s].unit for s, k in (("train", 1), ("val", 1), ("test-selection", 3),
                                                   ("test-imagination", 2))}


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """(root, {split: manifest}) of a small dataset holding all four splits."""
    from sim.dataset.build import BuildConfig, build

    root = tmp_path_factory.mktemp("dataset")
    manifests = {s: build(BuildConfig(s, root, n=n, **SMALL), progress=False) for s, n in SMALL_SIZES.items()}
    return root, manifests


@pytest.fixture(scope="session")
def tiny_run(small_dataset, tmp_path_factory):
    """A run directory trained with ``toolsynth train --tiny`` on ``small_dataset``."""
    from toolsynth.cli import main

    out = tmp_path_factory.mktemp("run")
    assert main(["train", "--data", str(small_dataset[0]), "--tiny", "--out", str(out)]) == 0
    return out


@pytest.fixture
def interruptible():
    """SIGINT raising KeyboardInterrupt, as in a terminal, whatever the test run inherited: a job a
    script starts in the background has SIGINT ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)
