"""The soft silhouette rasterizer against finite differences, a dense reference and MuJoCo."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from learning.errors import LearningError
from learning.rasterizer import (
    DEFAULT_EPS,
    DEFAULT_SIGMA,
    SoftRasterizer,
    camera_tensors,
    cutoff_distance,
    project,
    sigma_from_ndc,
    soft_silhouette,
)
from models.cameras import tool_cameras, tool_topdown_camera

CAMERAS = (*tool_cameras(), tool_topdown_camera())
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def dense_soft_silhouette(uv: torch.Tensor, faces: torch.Tensor, size: int, sigma: float) -> torch.Tensor:
    """Reference SoftRas silhouette over every face x every pixel, differentiated by autograd.

    Args:
      uv: (N, V, 2) pixel coordinates (u column, v row) [px]; faces: (F, 3); sigma [px^2].

    Returns:
      (N, size, size) = 1 - prod_f (1 - sigmoid(delta d^2 / sigma)).
    """
    centres = torch.arange(size, dtype=uv.dtype, device=uv.device) + 0.5
    py, px = torch.meshgrid(centres, centres, indexing="ij")
    p = torch.stack([px, py], -1).reshape(1, 1, -1, 1, 2)  # (1, 1, P, 1, 2)
    a = uv[:, faces][:, :, None]  # (N, F, 1, 3, 2): corner k starts edge k
    d = a.roll(-1, dims=3) - a
    w = p - a  # (N, F, P, 3, 2)
    t = ((w * d).sum(-1) / (d * d).sum(-1).clamp_min(torch.finfo(uv.dtype).tiny)).clamp(0.0, 1.0)
    d2 = (w - t[..., None] * d).square().sum(-1).amin(-1)  # (N, F, P) squared distance to the triangle
    cross = d[..., 0] * w[..., 1] - d[..., 1] * w[..., 0]
    area = d[..., 0, 0] * d[..., 1, 1] - d[..., 0, 1] * d[..., 1, 0]  # (N, F, 1)
    inside = (cross * torch.sign(area)[..., None] > 0).all(-1)
    log_q = -torch.nn.functional.softplus(torch.where(inside, d2, -d2) / sigma)  # log(1 - D)
    return (-torch.expm1(log_q.sum(1))).view(-1, size, size)


def _cams(views: list[int], batch: int, dtype: torch.dtype = torch.float64, device: str = "cpu"):
    rot, lookat, extent = camera_tensors([CAMERAS[k] for k in views], device=device, dtype=dtype)
    return rot.expand(batch, -1, -1, -1), lookat.expand(batch, -1, -1), extent.expand(batch, -1)


def _random_mesh(gen: torch.Generator, batch: int, n_faces: int, scale: float = 0.3, dtype=torch.float64,
                 degenerate: bool = False):
    """Random triangles in the tool views; ``degenerate`` makes face 0 collinear, face 1 a segment.

    A degenerate face's distance is not differentiable in the corner off the segment (the
    nearest edge is a tie between different edges), so gradient checks leave them out.
    """
    v = (torch.rand(batch, 3 * n_faces, 3, generator=gen, dtype=dtype) * 2 - 1) * scale
    faces = torch.arange(3 * n_faces).view(n_faces, 3)
    if degenerate:
        v[:, 2] = 0.5 * (v[:, 0] + v[:, 1])  # collinear corners
        faces[1, 2] = faces[1, 1]  # two corners on one vertex
    return v, faces


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_sigma_conversion_cites_softras_default() -> None:
    assert DEFAULT_SIGMA == pytest.approx(1e-4 * 32**2)  # SoftRas' 1e-4 NDC^2 at 64 x 64
    assert sigma_from_ndc(1e-4, 128) == pytest.approx(4 * DEFAULT_SIGMA)
    d = cutoff_distance(DEFAULT_SIGMA, DEFAULT_EPS)
    assert 1.0 / (1.0 + math.exp(d * d / DEFAULT_SIGMA)) == pytest.approx(DEFAULT_EPS)


def test_project_matches_ortho_camera() -> None:
    pts = np.random.default_rng(0).uniform(-0.4, 0.4, (2, 7, 3))
    rot, lookat, extent = _cams(list(range(13)), 2)
    uv = project(torch.tensor(pts), rot, lookat, extent, 48)
    for k, cam in enumerate(CAMERAS):
        np.testing.assert_allclose(uv[:, k].numpy(), cam.project(pts, 48)[..., :2], atol=1e-9)


@pytest.mark.parametrize("sigma", [sigma_from_ndc(1e-4, 20), 0.3, 2.0])
def test_matches_dense_reference(sigma: float) -> None:
    gen = torch.Generator().manual_seed(1)
    rot, lookat, extent = _cams([0, 5, 12], 2)
    for degenerate in (True, False):
        v, faces = _random_mesh(gen, 2, 10, degenerate=degenerate)
        v[1, 6:9] *= 8.0  # one face much larger than the image: many tiles, clamped windows
        uv = project(v, rot, lookat, extent, 20).reshape(6, -1, 2)
        ref = dense_soft_silhouette(uv, faces, 20, sigma)
        # Culling drops factors (1 - D) with D < eps, which can only lower I, by at most F * eps.
        out = soft_silhouette(v, faces, rot, lookat, extent, 20, sigma).reshape(6, 20, 20)
        diff = ref - out
        assert diff.min() >= -1e-12 and diff.max() <= len(faces) * DEFAULT_EPS
        out = soft_silhouette(v, faces, rot, lookat, extent, 20, sigma, eps=1e-15).reshape(6, 20, 20)
        torch.testing.assert_close(out, ref, atol=1e-10, rtol=0)
    # With a negligible eps the gradients agree to rounding too.
    vv = v.clone().requires_grad_()
    out = soft_silhouette(vv, faces, rot, lookat, extent, 20, sigma, eps=1e-15)
    torch.testing.assert_close(out.reshape(6, 20, 20), ref, atol=1e-10, rtol=0)
    w = torch.randn(out.shape, generator=gen, dtype=out.dtype)
    (grad,) = torch.autograd.grad((out * w).sum(), vv)
    vr = v.clone().requires_grad_()
    ref = dense_soft_silhouette(project(vr, rot, lookat, extent, 20).reshape(6, -1, 2), faces, 20, sigma)
    (grad_ref,) = torch.autograd.grad((ref * w.reshape(ref.shape)).sum(), vr)
    torch.testing.assert_close(grad, grad_ref, atol=1e-8, rtol=1e-6)


@pytest.mark.parametrize("chunk, merge_cost", [(2**17, 0), (2**17, 10**9), (200, 10_000)])
def test_tiling_is_invisible(monkeypatch, chunk: int, merge_cost: int) -> None:
    """Exact tile shapes, everything padded to one shape, and many tiny chunks give one answer."""
    from learning import rasterizer

    monkeypatch.setitem(rasterizer._CHUNK_ELEMENTS, "cpu", chunk)
    monkeypatch.setattr(rasterizer, "_CHUNK_COST_PX", merge_cost)
    gen = torch.Generator().manual_seed(8)
    v, faces = _random_mesh(gen, 2, 40, scale=0.35)
    v[:, :6] *= 3.0  # two faces with windows larger than a tile
    rot, lookat, extent = _cams([4, 12], 2)
    vv = v.clone().requires_grad_()
    out = soft_silhouette(vv, faces, rot, lookat, extent, 24, 0.3, eps=1e-15)
    (grad,) = torch.autograd.grad(out.sum(), vv)
    vr = v.clone().requires_grad_()
    ref = dense_soft_silhouette(project(vr, rot, lookat, extent, 24).reshape(4, -1, 2), faces, 24, 0.3)
    (grad_ref,) = torch.autograd.grad(ref.sum(), vr)
    torch.testing.assert_close(out.reshape(4, 24, 24), ref, atol=1e-10, rtol=0)
    torch.testing.assert_close(grad, grad_ref, atol=1e-8, rtol=1e-6)


@pytest.mark.parametrize("eps", [DEFAULT_EPS, 1e-12])
def test_gradcheck(eps: float) -> None:
    gen = torch.Generator().manual_seed(2)
    v, faces = _random_mesh(gen, 1, 4, scale=0.25)
    rot, lookat, extent = _cams([1, 12], 1)
    v.requires_grad_()
    assert torch.autograd.gradcheck(lambda x: soft_silhouette(x, faces, rot, lookat, extent, 14, 1.5, eps), (v,))
    assert torch.autograd.gradcheck(lambda x: soft_silhouette(x, faces, rot, lookat, extent, 14, 0.2, eps), (v,))


def test_output_is_bounded_and_finite() -> None:
    gen = torch.Generator().manual_seed(3)
    v, faces = _random_mesh(gen, 2, 16, scale=1.5, dtype=torch.float32, degenerate=True)
    v = v.requires_grad_()
    rot, lookat, extent = _cams([0, 3, 12], 2, torch.float32)
    for sigma in (1e-5, DEFAULT_SIGMA, 10.0):
        out = soft_silhouette(v, faces, rot, lookat, extent, 32, sigma)
        assert out.shape == (2, 3, 32, 32) and out.dtype == torch.float32
        assert torch.isfinite(out).all() and out.min() >= 0.0 and out.max() <= 1.0
        (grad,) = torch.autograd.grad(out.sum(), v)
        assert torch.isfinite(grad).all()


def test_far_face_contributes_nothing() -> None:
    gen = torch.Generator().manual_seed(4)
    v, faces = _random_mesh(gen, 1, 6)
    far = torch.tensor([[[50.0, 50.0, 0.0], [51.0, 50.0, 0.0], [50.0, 51.0, 0.0]]], dtype=v.dtype)
    v_all = torch.cat([v, far], dim=1).requires_grad_()
    faces_all = torch.cat([faces, torch.tensor([[18, 19, 20]])])
    rot, lookat, extent = _cams([2, 12], 1)
    base = soft_silhouette(v, faces, rot, lookat, extent, 24)
    out = soft_silhouette(v_all, faces_all, rot, lookat, extent, 24)
    assert torch.equal(out, base)
    (grad,) = torch.autograd.grad(out.sum(), v_all)
    assert torch.equal(grad[0, 18:], torch.zeros(3, 3, dtype=v.dtype))
    # Nothing in view at all: zeros, and a zero (not missing) gradient.
    far_only = far.clone().requires_grad_()
    out = soft_silhouette(far_only, torch.tensor([[0, 1, 2]]), rot, lookat, extent, 24)
    assert torch.equal(out, torch.zeros_like(out))
    (grad,) = torch.autograd.grad(out.sum(), far_only)
    assert torch.equal(grad, torch.zeros_like(grad))


def test_boundary_vertices_get_outward_gradient() -> None:
    # A 0.2 m square (two triangles) seen from the top: growing it grows the silhouette.
    v = torch.tensor([[[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]],
                     dtype=torch.float64, requires_grad=True)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    rot, lookat, extent = _cams([12], 1)
    for sigma in (DEFAULT_SIGMA, 1.0):
        (grad,) = torch.autograd.grad(soft_silhouette(v, faces, rot, lookat, extent, 64, sigma).sum(), v)
        outward = (grad[0, :, :2] * v[0, :, :2].detach()).sum(-1)
        assert (outward > 0).all(), grad
        assert grad[0, :, 2].abs().max() <= 1e-9 * grad.abs().max()  # depth is invisible from the top


def test_agrees_with_mujoco_segmentation() -> None:
    from models.tools import tool_mesh
    from sim.render import render_tool_views
    from sim.specs import ToolSpec

    tools = [ToolSpec("stick", handle_length=0.5, handle_width=0.04, thickness=0.02),
             ToolSpec("hook", handle_length=0.45, handle_width=0.04, thickness=0.02, hook_length=0.12,
                      hook_side="left")]
    views = [0, 1, 2, 4, 7, 12]
    rot, lookat, extent = _cams(views, 1, torch.float32)
    for size in (64, 128):
        for spec in tools:
            mesh = tool_mesh(spec)
            _, sil = render_tool_views(mesh, spec.texture, size)
            v = torch.tensor(mesh.vertices, dtype=torch.float32)[None]
            soft = soft_silhouette(v, torch.tensor(mesh.faces), rot, lookat, extent, size, sigma=1e-5)
            hard = soft[0].numpy() > 0.5
            for i, k in enumerate(views):
                assert _iou(hard[i], sil[k]) >= 0.97, (spec, size, k, _iou(hard[i], sil[k]))


def test_module_wrapper() -> None:
    gen = torch.Generator().manual_seed(5)
    v, faces = _random_mesh(gen, 2, 5, dtype=torch.float32)
    rot, lookat, extent = _cams([0, 6], 2, torch.float32)
    ras = SoftRasterizer(size=32)
    assert ras.sigma == pytest.approx(sigma_from_ndc(1e-4, 32)) and "size=32" in repr(ras)
    torch.testing.assert_close(ras(v, faces, rot, lookat, extent),
                               soft_silhouette(v, faces, rot, lookat, extent, 32, ras.sigma))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: {**a, "vertices": a["vertices"][0]}, "vertices must be"),
        (lambda a: {**a, "rotation": a["rotation"][:, :, :2]}, "rotation must be"),
        (lambda a: {**a, "lookat": a["lookat"][:1]}, "lookat must be"),
        (lambda a: {**a, "extent": a["extent"][..., None]}, "extent must be"),
        (lambda a: {**a, "faces": a["faces"] + 100}, "faces index vertices"),
        (lambda a: {**a, "faces": a["faces"].float()}, "faces must be"),
        (lambda a: {**a, "sigma": 0.0}, "sigma must be"),
        (lambda a: {**a, "size": 0}, "size must be"),
        (lambda a: {**a, "vertices": a["vertices"] * float("nan")}, "must be finite"),
    ],
)
def test_bad_inputs_say_what_was_expected(change, message: str) -> None:
    gen = torch.Generator().manual_seed(6)
    v, faces = _random_mesh(gen, 2, 3)
    rot, lookat, extent = _cams([0, 1], 2)
    args = {"vertices": v, "faces": faces, "rotation": rot, "lookat": lookat, "extent": extent, "size": 16,
            "sigma": 1.0}
    with pytest.raises(LearningError, match=message):
        soft_silhouette(**change(args))


@pytest.mark.parametrize("device", DEVICES)
def test_float32_on_each_device_matches_the_dense_reference(device: str) -> None:
    """The training precision, on the CPU and (where there is one) on CUDA: silhouettes and vertex
    gradients against the dense float64 reference of this file."""
    gen = torch.Generator().manual_seed(7)
    v, faces = _random_mesh(gen, 2, 12)
    rot, lookat, extent = _cams([3, 9], 2)
    vr = v.clone().requires_grad_()
    ref = dense_soft_silhouette(project(vr, rot, lookat, extent, 24).reshape(4, -1, 2), faces, 24, DEFAULT_SIGMA)
    w = torch.randn(ref.shape, generator=gen, dtype=ref.dtype)
    (grad_ref,) = torch.autograd.grad((ref * w).sum(), vr)
    vd = v.to(device, torch.float32).requires_grad_()
    out = soft_silhouette(vd, faces.to(device), *(t.to(device, torch.float32) for t in (rot, lookat, extent)), 24)
    assert out.device.type == device and out.dtype == torch.float32
    out = out.reshape(ref.shape)
    assert 0.05 < float(ref.detach().mean()) < 0.95  # the meshes cover part of each view: both sides are tested
    torch.testing.assert_close(out.double().cpu(), ref.detach(), atol=len(faces) * DEFAULT_EPS + 1e-5, rtol=0)
    (grad,) = torch.autograd.grad((out * w.to(device, torch.float32)).sum(), vd)
    torch.testing.assert_close(grad.double().cpu(), grad_ref, atol=1e-4 * float(grad_ref.abs().max()), rtol=1e-3)
