"""Losses: IoU bounds and identities, SoftRas regularisers on known meshes, gradients, task loss."""

from __future__ import annotations

import math

import pytest
import torch

from learning.errors import LearningError
from learning.losses import (
    flatten_loss,
    laplacian_loss,
    multiview_iou_loss,
    reconstruction_loss,
    silhouette_iou,
    task_loss,
)
from learning.template import TemplateConfig, edge_quads, make_template, uniform_laplacian


def _box(segments=(3, 9, 1)):
    v, f = make_template(TemplateConfig(segments=segments))
    return torch.tensor(v)[None], torch.tensor(f), torch.tensor(uniform_laplacian(f, len(v))), torch.tensor(edge_quads(f))


def test_iou_loss_is_zero_for_a_perfect_prediction():
    g = torch.Generator().manual_seed(0)
    target = (torch.rand(3, 2, 16, 16, generator=g) > 0.6).float()
    assert multiview_iou_loss(target.clone(), target).item() == pytest.approx(0.0, abs=1e-6)


def test_iou_loss_is_bounded_and_one_for_disjoint_silhouettes():
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        pred, target = torch.rand(2, 3, 8, 8, generator=g), torch.rand(2, 3, 8, 8, generator=g) ** 3
        loss = multiview_iou_loss(pred, target).item()
        assert 0.0 <= loss <= 1.0
    a = torch.zeros(1, 1, 8, 8)
    b = torch.zeros(1, 1, 8, 8)
    a[..., :4, :] = 1
    b[..., 4:, :] = 1
    assert multiview_iou_loss(a, b).item() == pytest.approx(1.0)
    half = a.clone()
    half[..., :2, :] = 0  # half of a, inside a: IoU = 0.5
    assert silhouette_iou(half.flatten(1), a.flatten(1)).item() == pytest.approx(0.5, abs=1e-6)


def test_iou_loss_accepts_channel_dim_and_rejects_shape_mismatch():
    pred = (torch.rand(2, 2, 8, 8) > 0.5).float()
    assert multiview_iou_loss(pred, pred[:, :, None]).item() == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(LearningError, match="shape"):
        multiview_iou_loss(pred, torch.rand(2, 3, 8, 8))


def test_iou_gradient_matches_finite_differences():
    g = torch.Generator().manual_seed(2)
    pred = torch.rand(1, 2, 4, 4, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.rand(1, 2, 4, 4, generator=g, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda p: multiview_iou_loss(p, target), (pred,))


def test_laplacian_is_translation_invariant_and_zero_on_flat_interior():
    v, _, lap, _ = _box()
    base = laplacian_loss(v, lap)
    assert torch.allclose(laplacian_loss(v + torch.tensor([0.1, -0.2, 0.05], dtype=v.dtype), lap), base)
    lx = lap @ v[0]
    interior = (v[0].abs() < v[0].abs().amax(0) - 1e-9).sum(1) == 2  # strictly inside one box face
    assert interior.any() and lx[interior].abs().max() < 1e-12


def test_flatten_loss_counts_the_box_right_angles():
    """A box has (cos 90 deg + 1)^2 = 1 per edge on its 12 edges and 0 on every flat edge."""
    v, _, _, quads = _box((3, 9, 1))
    n_sharp = 4 * (3 + 9 + 1)
    assert flatten_loss(v, quads).item() == pytest.approx(n_sharp, rel=1e-3)
    assert flatten_loss(v * 2.0 + 0.3, quads).item() == pytest.approx(n_sharp, rel=1e-3)


def test_regularisers_gradcheck():
    v, _, lap, quads = _box((1, 3, 1))
    v = (v + 0.003 * torch.randn(v.shape, generator=torch.Generator().manual_seed(3), dtype=v.dtype)).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: flatten_loss(x, quads).sum(), (v,))
    assert torch.autograd.gradcheck(lambda x: laplacian_loss(x, lap).sum(), (v,))


def test_reconstruction_loss_combines_with_softras_weights():
    v, _, lap, quads = _box()
    pred = torch.rand(1, 2, 8, 8, dtype=v.dtype)
    target = torch.rand(1, 2, 8, 8, dtype=v.dtype)
    out = reconstruction_loss(pred, target, v, lap, quads)
    # each part from its definition: 1 - soft IoU averaged over the 2 views, the box's 52 right-angled
    # edge quads (test_flatten_loss_counts_the_box_right_angles), SoftRas' weights 5e-3 and 5e-4
    iou = 1 - ((pred * target).sum((2, 3)) / (pred + target - pred * target).sum((2, 3))).mean()
    assert out["iou"].item() == pytest.approx(iou.item(), rel=1e-5)
    assert out["flatten"].item() == pytest.approx(4 * (3 + 9 + 1), rel=1e-3)
    assert out["laplacian"].item() == pytest.approx(laplacian_loss(v, lap).item())
    expected = iou + 5e-3 * laplacian_loss(v, lap) + 5e-4 * 52
    assert out["recon"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_task_loss_is_binary_cross_entropy_of_the_softmax():
    logits = torch.tensor([[0.3, 1.2], [2.0, -1.0]])
    label = torch.tensor([1.0, 1.0])
    p = torch.softmax(logits, 1)[:, 1]
    assert task_loss(logits, label).item() == pytest.approx(-torch.log(p).mean().item(), rel=1e-6)
    assert task_loss(torch.tensor([[0.0, 0.0]]), torch.tensor([0.0])).item() == pytest.approx(math.log(2))
    with pytest.raises(LearningError, match=r"\(B, 2\)"):
        task_loss(torch.zeros(2, 3), torch.zeros(2))


def test_laplacian_is_measured_in_units_of_the_regulariser_length():
    """A tetrahedron (0, e_x, e_y, e_z): every vertex has the other three as neighbours, so
    (Lx)_0 = -(1, 1, 1) / 3 (|.|^2 = 1/3) and (Lx)_1 = e_x - (e_y + e_z) / 3 (|.|^2 = 1 + 2/9 = 11/9,
    likewise for the others): 1/3 + 3 * 11/9 = 4 in whatever unit the vertices are given."""
    from learning.losses import REGULARISER_LENGTH

    faces = torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    lap = torch.tensor(uniform_laplacian(faces.numpy(), 4))
    unit = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dtype=lap.dtype)[None]
    # vertices one regulariser length apart: 4; one metre apart: 4 / 0.75^2
    assert laplacian_loss(unit * REGULARISER_LENGTH, lap).item() == pytest.approx(4.0, rel=1e-12)
    assert laplacian_loss(unit, lap).item() == pytest.approx(4.0 / 0.75**2, rel=1e-12)
