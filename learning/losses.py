"""Losses of the paper's model (§3): silhouette IoU + geometry regularisers, and the task loss.

L_recon = L_s + mu L_g (paper eq. 2) follows SoftRas (Liu et al. 2019, ``examples/recon``):
L_s is the multi-view soft IoU loss, L_g = lambda_lap Laplacian + lambda_flat flatten with
SoftRas' weights (``examples/recon/train.py``: LAMBDA_LAPLACIAN = 5e-3, LAMBDA_FLATTEN = 5e-4).
L_task (paper eq. 3) is the cross entropy over the classifier's two logits.

Pure functions of tensors; the fixed mesh operators come from ``learning.template``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from learning.errors import LearningError
from learning.train_config import LAMBDA_FLATTEN, LAMBDA_LAPLACIAN  # the regulariser weights, SoftRas'

#: SoftRas ``examples/recon/losses.py`` ``iou`` eps added to the union.
IOU_EPS = 1e-6
#: SoftRas ``FlattenLoss`` eps.
FLATTEN_EPS = 1e-6
#: Length unit of the regularisers [m]. SoftRas' objects live in a box 1 unit wide that about
#: fills its camera frame; our tool cameras frame 0.75 m (``models.cameras.TOOL_VIEW_EXTENT``),
#: so vertices are divided by 0.75 m before the Laplacian / flatten terms, which keeps SoftRas'
#: weights meaningful (the Laplacian term scales with length^2; FLATTEN_EPS is a length^2).
REGULARISER_LENGTH = 0.75


def silhouette_iou(pred: Tensor, target: Tensor, eps: float = IOU_EPS) -> Tensor:
    """Soft IoU per image: sum(I * Î) / (sum(I + Î - I * Î) + eps) (SoftRas ``iou``).

    Args:
      pred, target: (N, ...) in [0, 1]; all dimensions after the first are summed.

    Returns:
      (N,) in [0, 1].
    """
    if pred.shape != target.shape:
        raise LearningError(f"silhouette_iou needs equal shapes, got {tuple(pred.shape)} and {tuple(target.shape)}")
    dims = tuple(range(1, pred.dim()))
    inter = (pred * target).sum(dims)
    union = (pred + target - pred * target).sum(dims) + eps
    return inter / union


def multiview_iou_loss(pred: Tensor, target: Tensor) -> Tensor:
    """SoftRas' ``multiview_iou_loss``: mean over views and batch of 1 - IoU.

    Args:
      pred: (B, K, S, S) predicted silhouettes in [0, 1] of each mesh in its K views.
      target: (B, K, S, S) (or (B, K, 1, S, S)) ground-truth silhouettes in [0, 1].

    Returns:
      scalar in [0, 1].
    """
    if target.dim() == pred.dim() + 1 and target.shape[2] == 1:
        target = target.squeeze(2)
    if pred.dim() != 4 or pred.shape != target.shape:
        raise LearningError(
            f"multiview_iou_loss expects pred and target of shape (B, K, S, S), got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    b, k = pred.shape[:2]
    return 1.0 - silhouette_iou(pred.reshape(b * k, -1), target.reshape(b * k, -1)).mean()


def laplacian_loss(vertices: Tensor, laplacian: Tensor) -> Tensor:
    """SoftRas ``LaplacianLoss`` (average=False): sum_i ||(L x)_i||^2 per mesh.

    Args:
      vertices: (B, V, 3) [m].
      laplacian: (V, V) uniform Laplacian (``template.uniform_laplacian``).

    Returns:
      (B,) in units of ``REGULARISER_LENGTH``^2.
    """
    x = torch.matmul(laplacian, vertices / REGULARISER_LENGTH)
    return x.pow(2).sum((1, 2))


def flatten_loss(vertices: Tensor, quads: Tensor, eps: float = FLATTEN_EPS) -> Tensor:
    """SoftRas ``FlattenLoss`` (average=False): sum over edges of (cos theta + 1)^2, theta the
    angle between the two faces' in-plane normals to the edge (pi for a flat pair: loss 0).

    Args:
      vertices: (B, V, 3) [m].
      quads: (E, 4) long (v0, v1, v2, v3): edge v0-v1 and its opposite vertices (``template.edge_quads``).

    Returns:
      (B,) dimensionless.
    """
    v = vertices / REGULARISER_LENGTH
    v0, v1, v2, v3 = (v[:, quads[:, i]] for i in range(4))
    a = v1 - v0
    al2 = a.pow(2).sum(-1)
    al1 = (al2 + eps).sqrt()

    def perpendicular(b: Tensor) -> tuple[Tensor, Tensor]:
        bl2 = b.pow(2).sum(-1)
        bl1 = (bl2 + eps).sqrt()
        ab = (a * b).sum(-1)
        cos = ab / (al1 * bl1 + eps)
        sin = (1 - cos.pow(2) + eps).sqrt()
        cb = b - a * (ab / (al2 + eps))[..., None]  # component of b normal to the edge
        return cb, bl1 * sin

    cb1, l1 = perpendicular(v2 - v0)
    cb2, l2 = perpendicular(v3 - v0)
    cos = (cb1 * cb2).sum(-1) / (l1 * l2 + eps)
    return (cos + 1).pow(2).sum(-1)


def reconstruction_loss(pred: Tensor, target: Tensor, vertices: Tensor, laplacian: Tensor, quads: Tensor,
                        lambda_laplacian: float = LAMBDA_LAPLACIAN,
                        lambda_flatten: float = LAMBDA_FLATTEN) -> dict[str, Tensor]:
    """L_recon = L_s + lambda_lap mean(Laplacian) + lambda_flat mean(flatten) (paper eq. 2, SoftRas).

    Returns:
      dict of scalars: ``recon`` (the total), ``iou`` (L_s), ``laplacian``, ``flatten`` (unweighted means).
    """
    iou = multiview_iou_loss(pred, target)
    lap = laplacian_loss(vertices, laplacian).mean()
    flat = flatten_loss(vertices, quads).mean()
    return {"recon": iou + lambda_laplacian * lap + lambda_flatten * flat, "iou": iou, "laplacian": lap, "flatten": flat}


def task_loss(logits: Tensor, label: Tensor) -> Tensor:
    """L_task (paper eq. 3): cross entropy over sigma's 2 logits; class 1 = feasible.

    Args:
      logits: (B, 2).
      label: (B,) in {0, 1} (float or integer).

    Returns:
      scalar, mean over the batch [nats].
    """
    if logits.dim() != 2 or logits.shape[1] != 2 or label.shape != logits.shape[:1]:
        raise LearningError(f"task_loss expects logits (B, 2) and label (B,), got {tuple(logits.shape)} and {tuple(label.shape)}")
    return F.cross_entropy(logits, label.round().long())
