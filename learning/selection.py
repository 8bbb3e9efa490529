"""Tool selection (paper §4): score each of three tools with σ and pick the most likely to succeed."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader

from learning.networks import ToolSynthModel
from sim.specs import SCENARIO_TYPES


@torch.no_grad()
def select_tools(model: ToolSynthModel, dataset, batch_size: int = 32, device: str | torch.device | None = None,
                 mirror: bool = False) -> dict[str, list]:
    """Runs selection over a ``test-selection`` dataset (items with 3 tools).

    The input view of each tool is the first of its two dataset views (a seeded random view).
    ``mirror`` (an extension): each tool's score is the mean of σ on the pair as given and on its
    mirror image, the task image and the tool view both flipped left to right. The world is
    symmetric in x and the tool views a ring every 30° (``models.cameras``), so the mirrored pair
    is a task and a view of the mirrored tool, with the same answer
    (``benchmarks/mirror_probe.py``).

    Returns:
      {"chosen": [int], "correct": [bool], "types": [str], "probs": [[p0, p1, p2]]} per task.
    """
    device = model.faces.device if device is None else device  # default: where the model is, not moved
    model.eval().to(device)
    out: dict[str, list] = {"chosen": [], "correct": [], "types": [], "probs": []}
    for batch in DataLoader(dataset, batch_size=batch_size):
        rgb = batch["view_rgb"][:, :, 0].to(device)  # (B, 3 tools, 3, S, S)
        sil = batch["view_sil"][:, :, 0].to(device)
        B = rgb.shape[0]
        task = batch["task_image"].to(device)
        p = _scores(model, task, rgb, sil)
        if mirror:
            p = (p + _scores(model, task.flip(-1), rgb.flip(-1), sil.flip(-1))) / 2
        chosen = p.argmax(dim=1)
        labels = batch["label"]
        out["chosen"] += chosen.tolist()
        out["correct"] += (labels[torch.arange(B), chosen] == 1).tolist()
        out["types"] += [SCENARIO_TYPES[int(s)] for s in batch["scenario"]]
        out["probs"] += p.tolist()
    return out


def _scores(model: ToolSynthModel, task: torch.Tensor, rgb: torch.Tensor, sil: torch.Tensor) -> torch.Tensor:
    """(B, T) σ's success probability of T tools (views (B, T, 3, S, S)) on B task images, in float64:
    in float32 it is exactly 1 beyond a logit margin of about 17, and argmax would pick the first of
    two such tools."""
    B, T = rgb.shape[:2]
    z_tool = model.encode_tool(rgb.flatten(0, 1), sil.flatten(0, 1))  # (B*T, D)
    z_task = model.encode_task(task)  # (B, 256)
    logits = model.logits(z_task.repeat_interleave(T, 0), z_tool).double()
    return torch.sigmoid(logits[:, 1] - logits[:, 0]).view(B, T).cpu()  # = softmax's success share
