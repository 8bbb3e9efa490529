"""What the predictor's training budget allows with perfect encoders: σ on exact numbers, as JSON.

    python benchmarks/budget_probe.py --selection --out docs/benchmarks/budget_probe.json

Appendix B's σ (``learning.networks.Classifier``) is trained on the train split (A-D) with
the exact numbers the dataset was made from in place of z_G and z_T (``predictor_probe``'s
``task_numbers`` and ``tool_numbers``, in train-spread units), for every budget of ``BUDGETS``:
Adam steps, batch, learning rate, constant or cosine. Every ``--every`` steps it is scored on
all of val; the step with the lowest val task loss on A-D is kept, as ``toolsynth train``
selects. Since neither encoder can lose anything here, what a budget leaves short on a type
is the budget's, not ψ's or φ's.

With ``--selection``, each budget's selected σ also picks one of three tools for every task of
``test-selection`` from the exact numbers (``learning.selection``'s rule, highest success
probability): the selection accuracy that perfect encoders would reach at that budget. Nothing
is chosen on that split; it is scored once per budget, after the val selection.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from predictor_probe import (  # benchmarks/, the script's own folder
    Split,
    per_type,
    standardise,
    task_numbers,
    tool_numbers,
)
from tqdm import tqdm

from learning.checkpoint import write_json
from learning.networks import Classifier
from sim.dataset.reader import SplitReader
from sim.specs import SCENARIO_TYPES
from toolsynth.cliutil import command_line


@dataclass(frozen=True)
class Budget:
    """Adam steps of ``batch`` pairs at rate ``lr``, constant or on a cosine to 0."""

    steps: int
    batch: int
    lr: float
    cosine: bool = False

    @property
    def samples(self) -> int:
        return self.steps * self.batch


BUDGETS = (
    Budget(5_000, 16, 1e-4),  # the paper's predictor stage (§4, appendix B)
    Budget(15_000, 16, 1e-4),  # three times its steps (assets/checkpoints/*-long.pt)
    Budget(5_000, 16, 1e-3),
    Budget(5_000, 64, 1e-4),
    Budget(20_000, 16, 1e-4),
    Budget(10_000, 128, 1e-4),
    Budget(5_000, 16, 1e-4, cosine=True),
    Budget(5_000, 16, 1e-3, cosine=True),
    Budget(15_000, 16, 1e-3, cosine=True),
    Budget(10_000, 128, 1e-3, cosine=True),  # predictor_probe's MLP budget
)


def exact_inputs(train: Split, task: np.ndarray, tool: np.ndarray) -> torch.Tensor:
    """Exact task and tool numbers side by side, in units of the train split's spread."""
    return torch.cat([standardise(train.task, task)[1], standardise(train.tool_num, tool, odd=(5,))[1]], -1)


def selection_inputs(reader: SplitReader, train: Split) -> tuple[torch.Tensor, np.ndarray]:
    """(tasks, 3, d) exact inputs of every task with each of its three tools, and whether each
    tool is the feasible one (tasks, 3)."""
    task = np.array([task_numbers(reader.task(i)) for i in range(len(reader))], np.float32)
    tools = np.array([tool_numbers(reader.tool_spec(j)) for j in range(reader.n_tools)], np.float32)
    return exact_inputs(train, np.repeat(task[:, None], 3, 1), tools[reader.tool_ids]), reader.labels == 1


@torch.no_grad()
def select(sigma: Classifier, x: torch.Tensor, right: np.ndarray, scenario: np.ndarray) -> dict[str, float]:
    """Selection accuracy [%] per type and in all: the tool with the highest success probability."""
    chosen = torch.softmax(sigma(x), -1)[..., 1].argmax(1).numpy()
    ok = right[np.arange(len(chosen)), chosen]
    out = {t: round(100 * float(ok[scenario == k].mean()), 1) for k, t in enumerate(SCENARIO_TYPES)}
    return out | {"total": round(100 * float(ok.mean()), 2)}


def fit(budget: Budget, x: torch.Tensor, y: torch.Tensor, xv: torch.Tensor, val: Split, every: int,
        seed: int = 0) -> tuple[dict, Classifier]:
    """σ trained on (x, y) with ``budget``; its val accuracy per type at the best val A-D loss,
    and σ at that step."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    sigma = Classifier(x.shape[1])
    opt = torch.optim.Adam(sigma.parameters(), budget.lr)
    yv, a_to_d = torch.from_numpy(val.label), val.scenario < 4
    best: dict = {"val_loss_A-D": math.inf}
    for step in tqdm(range(1, budget.steps + 1), desc=f"σ {budget.steps}x{budget.batch}", leave=False, disable=None):
        if budget.cosine:  # as learning.train.stage_lr
            opt.param_groups[0]["lr"] = budget.lr * 0.5 * (1 + math.cos(math.pi * (step - 1) / budget.steps))
        i = torch.randint(len(y), (budget.batch,), generator=g)
        loss = F.cross_entropy(sigma(x[i]), y[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % every == 0 or step == budget.steps:
            with torch.no_grad():
                z = sigma(xv)
            vl = float(F.cross_entropy(z, yv, reduction="none").numpy()[a_to_d].mean())
            if vl < best["val_loss_A-D"]:
                best = {"val_loss_A-D": round(vl, 4), "step": step, "acc": per_type(z.argmax(1).numpy(), val)}
                state = copy.deepcopy(sigma.state_dict())
    sigma.load_state_dict(state)
    return asdict(budget) | {"samples": budget.samples} | best, sigma


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("data"), help="dataset root (train and val splits)")
    p.add_argument("--every", type=int, default=500, help="steps between validations (toolsynth train: 500)")
    p.add_argument("--selection", action="store_true", help="also score each budget's σ on test-selection")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    train = Split(SplitReader(a.data / "train"))
    val = Split(SplitReader(a.data / "val"))
    x, xv = exact_inputs(train, train.task, train.tool_num), exact_inputs(train, val.task, val.tool_num)
    y = torch.from_numpy(train.label)
    if a.selection:
        sel = SplitReader(a.data / "test-selection")
        xs, right = selection_inputs(sel, train)
    rows = []
    for budget in BUDGETS:
        row, sigma = fit(budget, x, y, xv, val, a.every)
        if a.selection:
            row["selection"] = select(sigma, xs, right, sel.scenario)
        rows.append(row)
        print(row, flush=True)
    write_json(a.out, {"command": command_line(), "machine": platform.processor() or platform.machine(),
                       "threads": a.threads, "torch": torch.__version__, "n_train": len(train), "n_val": len(val),
                       "budgets": rows, "seconds": round(time.perf_counter() - t0, 1)})


if __name__ == "__main__":
    main()
