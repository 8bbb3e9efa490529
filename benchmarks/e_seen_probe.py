"""Would σ imagine for E if it had seen E? A diagnostic of the E gap, not a result: E is never
trained on in the project's own runs (``sim.dataset.splits``), and nothing here is shipped.

    python benchmarks/e_seen_probe.py --checkpoint assets/checkpoints/task-driven-hardened.pt \
        --data data --work runs/e-seen --out docs/benchmarks/e_seen_probe.json
    python benchmarks/e_seen_probe.py --checkpoint assets/checkpoints/task-unaware-hardened.pt \
        --data data --work runs/e-seen-tu --out docs/benchmarks/e_seen_probe_task_unaware.json

1. builds a training split of the paper's size with E tasks as a fifth type (4,000 pairs per type,
   ``--work``/train; val is the dataset's own, linked);
2. hardens the checkpoint's σ for more rounds on it (``toolsynth harden``, the settings of the
   "more rounds do not help" control of ``docs/results/imagination-val/README.md``, whose rounds
   imagined A–D only), with the checkpoint's data fingerprint set to the new split's, which
   ``toolsynth harden`` otherwise refuses;
3. imagines for the 250 val instances of ``docs/results/imagination-val/`` with the result and
   writes the per-type success next to that control's;
4. scores σ before and after on all val pairs with their real tools (``learning.evaluate``, as
   ``toolsynth train`` validates), per type.

Only σ changes; ψ, ψ' and φ, which never saw E, stay as they are.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from learning.checkpoint import load_checkpoint, load_model, save_checkpoint, write_json
from learning.data import data_fingerprint
from learning.evaluate import evaluate
from sim.dataset import splits
from sim.dataset.build import BuildConfig, build
from sim.dataset.torch_data import ToolTaskDataset
from sim.specs import SCENARIO_TYPES
from toolsynth.cliutil import command_line

#: ``docs/results/imagination-val/README.md``, "More rounds do not help": the shipped σ of each
#: variant hardened eight more rounds on A–D with these settings and ``--seed 1`` (``CONTROL``).
HARDEN = ["--imagine-lr", "0.1", "--latent-region", "1", "--latent-space", "principal", "--snapshots", "3", "10", "30",
          "100", "--max-steps", "1000", "--steps", "500", "--real-items", "8000", "--rounds", "8", "--seed", "1"]
VAL_EVAL = ["--n", "250", "--imagination-split", "val", "--no-selection", "--latent-region", "1",
            "--latent-space", "principal", "--lr", "0.1"]
CONTROL = "docs/results/imagination-val/continued/{variant}/round8/table1.json"


def run(cmd: list[str]) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a shipped hardened checkpoint, of either variant")
    p.add_argument("--data", type=Path, required=True, help="the dataset root the checkpoint was trained on")
    p.add_argument("--work", type=Path, required=True, help="folder for the split, the runs and the evaluation")
    p.add_argument("--out", type=Path, required=True, help="JSON summary")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)

    train = splits.SPLITS["train"]
    splits.SPLITS["train"] = dataclasses.replace(train, types=(*train.types, "E"))  # this process only: workers=1
    build(BuildConfig(split="train", out=a.work, workers=1))
    if not (a.work / "val").exists():
        (a.work / "val").symlink_to((a.data / "val").resolve(), target_is_directory=True)
    fingerprint = data_fingerprint(ToolTaskDataset(a.work / "train"))

    base = a.work / "base.pt"
    ck = load_checkpoint(a.checkpoint)
    variant = ck.stage
    save_checkpoint(base, dataclasses.replace(ck, data_fingerprint=fingerprint), half=True)
    run(["toolsynth", "harden", "--checkpoint", str(base), "--data", str(a.work), "--out", str(a.work / "harden"),
         *HARDEN, "--workers", str(a.workers)])
    ev = a.work / "eval"
    run(["toolsynth", "eval", "--checkpoints", str(a.work / "harden" / "hardened.pt"), "--data", str(a.data),
         "--out", str(ev), "--methods", variant, *VAL_EVAL, "--workers", str(a.workers)])

    def rates(path: Path) -> dict:
        rows = json.loads(path.read_text())["imagination"][variant]
        return {t: f"{rows[t]['successes']}/{rows[t]['n']}" for t in (*SCENARIO_TYPES, "total")}

    def accuracy(path: Path) -> dict:
        model, _ = load_model(path)
        val = ToolTaskDataset(a.data / "val", tool_size=model.cfg.view_size, seed=0)
        metrics, _ = evaluate(model, DataLoader(val, batch_size=64), torch.device("cpu"))
        return {t: round(100 * metrics[f"acc_{t}"], 1) for t in SCENARIO_TYPES}

    write_json(a.out, {"command": command_line(), "checkpoint": str(a.checkpoint), "train_types": "ABCDE",
                       "train_fingerprint": fingerprint, "harden": HARDEN, "eval": VAL_EVAL,
                       "variant": variant,
                       "e_seen": rates(ev / "table1.json"), "control_a_to_d": rates(Path(CONTROL.format(variant=variant))),
                       "val_accuracy_before": accuracy(a.checkpoint),
                       "val_accuracy_e_seen": accuracy(a.work / "harden" / "hardened.pt")})
    print(json.dumps(json.loads(a.out.read_text()), indent=1))


if __name__ == "__main__":
    sys.exit(main())
