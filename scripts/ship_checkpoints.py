"""Copies a run's selected checkpoints to assets/checkpoints/ in half precision, with a model card.

    python scripts/ship_checkpoints.py RUN_DIR --command "toolsynth train ..."

Each variant's ``best.pt`` (lowest validation task loss, ``learning.train``) is written without
optimizer or resume state, weights in float16; ``assets/checkpoints/README.md`` records the
command, data fingerprint, code version, selection step and the run's validation metrics.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learning.checkpoint import MODEL_VARIANTS, load_checkpoint, save_checkpoint
from learning.train import stage_seconds
from sim.dataset.store import write_text
from sim.specs import SCENARIO_TYPES

ASSETS = Path(__file__).resolve().parent.parent / "assets" / "checkpoints"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("--command", required=True, help="the training command, for the model card")
    p.add_argument("--out", type=Path, default=ASSETS)
    p.add_argument("--notes", default="", help="extra Markdown for the model card")
    args = p.parse_args()
    metrics = json.loads((args.run / "metrics.json").read_text())
    args.out.mkdir(parents=True, exist_ok=True)
    seconds = stage_seconds(args.run)
    checkpoints = {v: load_checkpoint(args.run / v / "best.pt") for v in MODEL_VARIANTS}  # all read before any write
    rows = []
    for v, ck in checkpoints.items():
        ck.optimizer, ck.trainer = None, None
        path = save_checkpoint(args.out / f"{v}.pt", ck, half=True)
        m = {k: float("nan") if x is None else x for k, x in metrics.get(v, {}).items()}  # null: no items
        rows.append((v, ck, path, m))
    lines = ["# Shipped checkpoints", "",
             "Trained by:", "", "```bash", args.command, "```", "",
             (f"Data fingerprint (train split): `{rows[0][1].data_fingerprint}`; code `{rows[0][1].code_version}`; "
             f"seed {rows[0][1].seed}; device {metrics.get('device', '?')}."), "",
             "Training time per stage (seconds spent in the stage's steps and validations, summed over "
             "resumes, from each stage's `final.pt`): " + ", ".join(
                 f"{name} {sec / 60:.1f} min" for name, sec in seconds.items())
             + f"; total {sum(seconds.values()) / 60:.1f} min.", "",
             ("Weights are stored in float16 (loaded back into float32). Selection: the step with the lowest "
             "validation task loss on types A–D (E is never used for training or selection)."), "",
             "| file | step | MB | val task loss | val acc | A | B | C | D | E | val silhouette IoU |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for v, ck, path, m in rows:
        accs = " | ".join(f"{100 * m[f'acc_{t}']:.1f}" if f"acc_{t}" in m else "?" for t in SCENARIO_TYPES)
        lines.append(f"| `{path.name}` | {ck.step} | {path.stat().st_size / 1e6:.1f} | {m.get('task_loss', float('nan')):.3f} "
                     f"| {100 * m.get('acc', float('nan')):.1f} | {accs} | {m.get('iou_heldout', float('nan')):.3f} |")
    if args.notes:
        lines += ["", args.notes]
    lines += ["", "Full metrics of the run:", "", "```json", json.dumps(metrics, indent=2), "```", ""]
    write_text(args.out / "README.md", "\n".join(lines))
    print("\n".join(lines[:20]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
