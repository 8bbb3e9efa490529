"""Validation metrics: silhouette IoU on held-out tool views and task accuracy per scenario type."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

from learning.data import to_device
from learning.losses import silhouette_iou
from learning.networks import ToolSynthModel
from sim.dataset.splits import SPLITS
from sim.specs import SCENARIO_TYPES

#: Sharpness of the rasterizer for the hard IoU [px^2]: the sigma -> 0 limit (cutoff 0.1 px), i.e.
#: the mesh's exact coverage of pixel centres, as MuJoCo renders the ground truth. At the
#: training sigma (SoftRas' 1e-4 NDC^2 = 0.1 px^2 at 64 px) silhouettes bleed by about a pixel
#: where faces overlap, which alone drops the IoU of the *exact* tool mesh to 0.6-0.8 on thin
#: tools; at 1e-3 px^2 the exact mesh scores 0.97-0.99 against MuJoCo's segmentation.
EVAL_SIGMA = 1e-3


def hard_iou(pred: Tensor, target: Tensor, threshold: float = 0.5) -> Tensor:
    """(N, ...) -> (N,) IoU of the binarised silhouettes (pred > threshold vs target > threshold);
    1 where both are empty."""
    p, t = pred > threshold, target > threshold
    dims = tuple(range(1, p.dim()))
    inter = (p & t).sum(dims).float()
    union = (p | t).sum(dims).float()
    return torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union))


@torch.no_grad()
def evaluate(model: ToolSynthModel, batches: Iterable[Mapping[str, Tensor]], device: torch.device,
             task: bool = True, select_scenarios: tuple[str, ...] = SPLITS["train"].types,
             n_images: int = 8) -> tuple[dict[str, float], dict[str, Tensor]]:
    """Runs the model on validation batches (in eval mode; restores the previous mode).

    z_T is encoded from view i (``view_*[:, 0]``) only; the decoded mesh is rendered in view i
    (``iou_input``) and in the other view j, never shown to psi (``iou_heldout``).

    Returns:
      metrics: ``iou_heldout`` / ``iou_input`` (hard IoU of the mesh's sharp silhouette,
        ``EVAL_SIGMA``, and the ground truth, both at 0.5; mean over items), ``soft_iou_heldout``
        (SoftRas' soft IoU at the training sigma); with ``task``: ``task_loss`` (mean cross entropy over items of
        ``select_scenarios``: the checkpoint-selection criterion), ``task_loss_all``, ``acc``
        (over ``select_scenarios``), ``acc_A`` .. ``acc_E`` and ``n_A`` .. ``n_E`` for the types present.
      images: first ``n_images`` items' ``input`` (n, 3, S, S), ``pred`` and ``target`` (n, 1, S, S) in view j.
    """
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    n_total = 0
    per_type_n = torch.zeros(len(SCENARIO_TYPES))
    per_type_correct = torch.zeros(len(SCENARIO_TYPES))
    per_type_loss = torch.zeros(len(SCENARIO_TYPES))
    images: dict[str, Tensor] = {}
    try:
        for raw in batches:
            b = to_device(raw, device)
            z_tool = model.encode_tool(b["view_rgb"][:, 0], b["view_sil"][:, 0])
            vertices, _ = model.decode(z_tool)
            pred = model.silhouettes(vertices, b["view_index"], sigma=EVAL_SIGMA)  # (B, 2, S, S)
            soft = model.silhouettes(vertices, b["view_index"][:, 1:])[:, 0]  # training sigma, view j
            target = b["view_sil"][:, :, 0]
            n = pred.shape[0]
            n_total += n
            for name, v in (("iou_input", hard_iou(pred[:, 0], target[:, 0])),
                            ("iou_heldout", hard_iou(pred[:, 1], target[:, 1])),
                            ("soft_iou_heldout", silhouette_iou(soft, target[:, 1]))):
                sums[name] = sums.get(name, 0.0) + float(v.sum())
            if not images:
                k = min(n_images, n)
                images = {"input": b["view_rgb"][:k, 0].cpu(), "pred": soft[:k, None].cpu(),
                          "target": target[:k, 1:2].cpu()}
            if task:
                logits = model.logits(model.encode_task(b["task_image"]), z_tool)
                label = b["label"].round().long()
                loss = F.cross_entropy(logits, label, reduction="none")
                correct = (logits.argmax(1) == label).float()
                s = b["scenario"].long().cpu()
                per_type_n += torch.bincount(s, minlength=len(SCENARIO_TYPES)).float()
                per_type_correct.index_add_(0, s, correct.cpu())
                per_type_loss.index_add_(0, s, loss.cpu())
    finally:
        model.train(was_training)
    metrics = {k: v / max(n_total, 1) for k, v in sums.items()}
    if task:
        sel = torch.tensor([SCENARIO_TYPES.index(t) for t in select_scenarios], dtype=torch.long)
        n_sel = float(per_type_n[sel].sum())
        metrics["task_loss"] = float(per_type_loss[sel].sum()) / n_sel if n_sel else float("nan")
        metrics["acc"] = float(per_type_correct[sel].sum()) / n_sel if n_sel else float("nan")
        metrics["task_loss_all"] = float(per_type_loss.sum() / per_type_n.sum().clamp(min=1))
        for i, name in enumerate(SCENARIO_TYPES):
            if per_type_n[i] > 0:
                metrics[f"acc_{name}"] = float(per_type_correct[i] / per_type_n[i])
                metrics[f"n_{name}"] = int(per_type_n[i])
    return metrics, images


def image_grid(images: Mapping[str, Tensor]) -> Tensor:
    """(3, n S, 3 S) grid: one row per item, columns input view i | predicted silhouette j | target j."""
    rgb = images["input"]
    cols = [rgb, images["pred"].expand_as(rgb), images["target"].expand_as(rgb)]
    rows = torch.cat(cols, dim=3)  # (n, 3, S, 3 S)
    return torch.cat(list(rows), dim=1).clamp(0, 1)
