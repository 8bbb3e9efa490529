"""Tool selection by several trained models at once (an extension), chosen on val, as JSON.

    python benchmarks/selection_ensemble.py --data data --out docs/benchmarks/selection_ensemble.json \
        --checkpoints assets/checkpoints/task-{driven,unaware}{,-long,-sharp,-sharp-long,-hardened}.pt

Each model scores a (task, tool) pair with its own ψ, φ and σ; an ensemble's score is the mean of
its members' success probabilities. Chosen on val only: every model alone, all of them, and the
members a greedy forward search adds while they raise the ensemble's val accuracy on A–D (E is
never used for a choice). Then tool selection on test-selection (three tools, exactly one
feasible, as ``toolsynth eval``) for each model alone and for both ensembles.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from learning.checkpoint import load_model, write_json
from learning.selection import select_tools
from learning.stats import rates_by_type
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES
from toolsynth.cliutil import command_line

A_TO_D = [SCENARIO_TYPES.index(t) for t in "ABCD"]


@torch.no_grad()
def val_probabilities(model, data: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ's success probability of every val item from its input view (the views training
    validates on: seed 0), with the items' labels and types."""
    dataset = ToolTaskDataset(data / "val", tool_size=model.cfg.view_size, seed=0)
    probs, labels, types = [], [], []
    for b in DataLoader(dataset, batch_size=100):
        z_tool = model.encode_tool(b["view_rgb"][:, 0], b["view_sil"][:, 0])
        probs.append(model.success_probability(model.encode_task(b["task_image"]), z_tool).numpy())
        labels.append(b["label"].round().numpy())
        types.append(b["scenario"].numpy())
    return np.concatenate(probs), np.concatenate(labels), np.concatenate(types)


def accuracy(p: np.ndarray, labels: np.ndarray, types: np.ndarray) -> dict[str, float]:
    correct = (p >= 0.5) == (labels == 1)
    out = {t: float(correct[types == i].mean()) for i, t in enumerate(SCENARIO_TYPES) if (types == i).any()}
    out["A-D"] = float(correct[np.isin(types, A_TO_D)].mean())
    return out


def greedy(val: dict[str, np.ndarray], labels: np.ndarray, types: np.ndarray) -> list[str]:
    """Members added one at a time, each the one that raises the ensemble's val A–D accuracy most,
    while one does (ties: the first given)."""
    chosen: list[str] = []
    best = -1.0
    while True:
        scores = {name: accuracy(np.mean([val[m] for m in [*chosen, name]], axis=0), labels, types)["A-D"]
                  for name in val if name not in chosen}
        if not scores:
            return chosen
        name = max(scores, key=lambda n: scores[n])
        if scores[name] <= best:
            return chosen
        chosen.append(name)
        best = scores[name]


def selection(probs: list[np.ndarray], labels: np.ndarray, types: list[str]) -> dict:
    p = np.mean(probs, axis=0)
    correct = labels[np.arange(len(p)), p.argmax(1)] == 1
    rates = rates_by_type(correct.tolist(), types)
    return {k: {"successes": r.successes, "n": r.n, "mean": r.mean, "ci95": r.ci95} for k, r in rates.items()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoints", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, required=True, help="dataset root with val and test-selection")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    val, test = {}, {}
    for path in a.checkpoints:
        model, _ = load_model(path)
        model.requires_grad_(False)
        val[path.name], labels, types = val_probabilities(model, a.data)
        dataset = ToolTaskDataset(a.data / "test-selection", tool_size=model.cfg.view_size)
        sel = select_tools(model, dataset, batch_size=50)
        test[path.name], test_types = np.array(sel["probs"]), sel["types"]
        test_labels = np.asarray(dataset.reader.labels).reshape(len(dataset), -1)  # (tasks, 3 tools)
        chosen = test[path.name].argmax(1)
        assert (test_labels[np.arange(len(chosen)), chosen] == 1).tolist() == sel["correct"]
        print(path.name, accuracy(val[path.name], labels, types), flush=True)
    members = greedy(val, labels, types)
    ensembles = {"all": list(val), "greedy on val": members}
    out = {"command": command_line(), "machine": platform.processor() or platform.machine(),
           "val_accuracy": {name: accuracy(v, labels, types) for name, v in val.items()}
           | {f"ensemble: {k}": accuracy(np.mean([val[m] for m in ms], axis=0), labels, types)
              for k, ms in ensembles.items()},
           "ensembles": ensembles,
           "test_selection": {name: selection([test[name]], test_labels, test_types) for name in test}
           | {f"ensemble: {k}": selection([test[m] for m in ms], test_labels, test_types)
              for k, ms in ensembles.items()}}
    out["seconds"] = round(time.perf_counter() - t0, 1)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.out, out)
    for k, ms in ensembles.items():
        print(k, ms, out["val_accuracy"][f"ensemble: {k}"], out["test_selection"][f"ensemble: {k}"]["total"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
