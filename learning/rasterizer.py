"""Differentiable soft silhouette rasterizer (SoftRas, Liu et al. 2019, silhouette channel only).

For a face f and a pixel p with centre c(p) (DESIGN §3 / ``models.cameras``: pixel (i, j) is
centred at (j + 0.5, i + 0.5) [px]),

    D_f(p) = sigmoid(delta_f(p) * d(p, f)^2 / sigma),
    I(p)   = 1 - prod_f (1 - D_f(p)),

where d is the Euclidean screen distance [px] from c(p) to the face's projected triangle
(measured to its boundary, so it is 0 on the edges) and delta = +1 inside, -1 outside (SoftRas
eq. 1 and its silhouette aggregate). Every face counts, front- or back-facing, as in SoftRas'
silhouette. All cameras are orthographic (``models.cameras.OrthoCamera``).

Units of sigma. SoftRas measures distances in NDC ([-1, 1] across the image), we measure them
in pixels, so ``sigma_px = sigma_ndc * (size / 2) ** 2``. The default is SoftRas' mesh
reconstruction setting, sigma_ndc = 1e-4 at 64 x 64 (``examples/recon/train.py``: SIGMA_VAL,
IMAGE_SIZE), i.e. ``DEFAULT_SIGMA`` = 0.1024 px^2.

Culling. As in SoftRas' kernel, a (face, pixel) pair is skipped when the pixel is outside the
face and D < eps, i.e. d^2 >= sigma * ln(1/eps - 1); eps = 1e-4 is SoftRas' ``dist_eps``
default (``SoftRasterizer``). At the default sigma this is a cutoff of 0.97 px, so a face only
touches its bounding box dilated by about a pixel. Each skipped factor changes I by less than
eps. (SoftRas' reconstruction example uses dist_eps = 1e-10, a 1.5 px cutoff; ``eps`` is a
parameter for that.)

Algorithm (pure, vectorised torch; same code on CPU and CUDA):
  1. project the vertices (autograd), one triangle per (image, face) "item";
  2. each item's window = its bounding box dilated by the cutoff, clamped to the image;
  3. windows are cut into square tiles of T x T pixels, T chosen per call to minimise the
     padded work; every tile is one row of a dense (tiles, 3 edges, T, T) computation in which
     the pixel coordinates broadcast along rows and columns, so nothing per pixel is gathered;
  4. log(1 - D) = -softplus(delta d^2 / sigma) (stable inside the face) is summed into pixels
     with ``index_add_``, I = -expm1(sum).
  The backward pass is hand-written (``_SoftSilhouetteFn``): dI/dx = (1 - I) * D for the logit
  x = delta d^2 / sigma, and by the envelope theorem d(d^2)/da = -2 r (1 - t),
  d(d^2)/db = -2 r t for the nearest edge a -> b, nearest point a + t (b - a), r = c(p) - that
  point; the projection's backward stays with autograd.

Measured (``benchmarks/bench_rasterizer.py``, 2 CPU cores, torch 2.13): 32 silhouettes of a
1,280-face mesh at 64 x 64, forward + backward, see ``docs/benchmarks/rasterizer.json``;
against ~110 s for the dense F x pixels form. Pure torch meets the budget, so there is no
compiled extension.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from learning.errors import LearningError
from models.cameras import OrthoCamera

#: Image size of SoftRas' reconstruction experiments and of DESIGN §6's encoder views [px].
DEFAULT_SIZE = 64
#: SoftRas' sigma for silhouette reconstruction, in NDC^2 (``examples/recon/train.py`` SIGMA_VAL).
DEFAULT_SIGMA_NDC = 1e-4
#: SoftRas' ``dist_eps`` default (``SoftRasterizer``): pairs with D below it are skipped.
DEFAULT_EPS = 1e-4
#: Tile sizes tried per call [px]; the cost model is tiles * (T^2 + _TILE_OVERHEAD).
_TILE_SIZES = (2, 3, 4, 5, 6, 7, 8, 10, 12, 16)
_TILE_OVERHEAD = 8
#: Cap of d^2 / sigma (exp(-60) = 9e-27 is a normal float32; subnormals slow CPUs down ~10x).
_Z_MAX = 60.0


def sigma_from_ndc(sigma_ndc: float, size: int) -> float:
    """SoftRas' sigma [NDC^2] -> our sigma [px^2] for a ``size`` x ``size`` image."""
    return float(sigma_ndc) * (size / 2.0) ** 2


#: Default sigma [px^2]: SoftRas' 1e-4 [NDC^2] at 64 x 64 = 0.1024 px^2.
DEFAULT_SIGMA = sigma_from_ndc(DEFAULT_SIGMA_NDC, DEFAULT_SIZE)


def cutoff_distance(sigma: float, eps: float = DEFAULT_EPS) -> float:
    """Distance [px] beyond which a face's D outside it is below ``eps``: sqrt(sigma ln(1/eps - 1))."""
    return math.sqrt(sigma * math.log(1.0 / eps - 1.0))


def camera_tensors(cams: Sequence[OrthoCamera], device: torch.device | str | None = None,
                   dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor, Tensor]:
    """Stacks cameras for ``project`` / ``soft_silhouette``.

    Returns:
      rotation: (N, 3, 3), rows right, up, back of each camera in the world.
      lookat: (N, 3) [m].
      extent: (N,) field of view [m].
    """
    if len(cams) == 0 or not all(isinstance(c, OrthoCamera) for c in cams):
        raise LearningError(f"camera_tensors expects a non-empty sequence of OrthoCamera, got {cams!r}")
    rotation = torch.tensor([c.rotation for c in cams], dtype=dtype, device=device)
    lookat = torch.tensor([c.lookat for c in cams], dtype=dtype, device=device)
    extent = torch.tensor([c.extent for c in cams], dtype=dtype, device=device)
    return rotation, lookat, extent


def _check_cameras(vertices: Tensor, rotation: Tensor, lookat: Tensor, extent: Tensor, size: int) -> None:
    if vertices.dim() != 3 or vertices.shape[-1] != 3:
        raise LearningError(f"vertices must be (B, V, 3) [m], got shape {tuple(vertices.shape)}")
    b = vertices.shape[0]
    if rotation.dim() != 4 or rotation.shape[0] != b or rotation.shape[2:] != (3, 3):
        raise LearningError(f"rotation must be (B={b}, K, 3, 3), got shape {tuple(rotation.shape)}")
    k = rotation.shape[1]
    if tuple(lookat.shape) != (b, k, 3):
        raise LearningError(f"lookat must be (B={b}, K={k}, 3) [m], got shape {tuple(lookat.shape)}")
    if tuple(extent.shape) != (b, k):
        raise LearningError(f"extent must be (B={b}, K={k}) [m], got shape {tuple(extent.shape)}")
    if not isinstance(size, int) or isinstance(size, bool) or size < 1:
        raise LearningError(f"size must be a positive int [px], got {size!r}")


def project(vertices: Tensor, rotation: Tensor, lookat: Tensor, extent: Tensor, size: int) -> Tensor:
    """Orthographic projection to pixel coordinates, as ``OrthoCamera.project``.

    Args:
      vertices: (B, V, 3) [m].
      rotation: (B, K, 3, 3) camera rows (right, up, back).
      lookat: (B, K, 3) [m].
      extent: (B, K) [m].
      size: image size [px].

    Returns:
      (B, K, V, 2): column u and row v [px] (v grows downwards, pixel centres at +0.5).
    """
    _check_cameras(vertices, rotation, lookat, extent, size)
    rel = vertices[:, None, :, :] - lookat[:, :, None, :]  # (B, K, V, 3)
    cam = rel @ rotation[:, :, :2, :].transpose(-1, -2)  # (B, K, V, 2): right, up [m]
    scale = (size / extent)[:, :, None]  # [px / m]
    return torch.stack([size / 2 + cam[..., 0] * scale, size / 2 - cam[..., 1] * scale], dim=-1)


#: Elements per (3 edges, pixels, tiles) work tensor of one chunk: on a CPU a chunk's working
#: set stays in cache (2**17: fastest of 2**15 .. 2**22 on the 2-core machine); a GPU takes
#: everything at once.
_CHUNK_ELEMENTS = {"cpu": 2**17}
_CHUNK_ELEMENTS_DEFAULT = 2**26


class _Plan:
    """The tiles covering every (image, face) window, built once per forward pass.

    A window is the face's bounding box dilated by the cutoff and clamped to the image; it is
    cut into T x T tiles from its top-left corner. Tile pixels past the window are computed
    too (they hold the exact, small D of that face); those past the image's right or bottom
    edge land in the padding of a (size + T) x (size + T) accumulator and are dropped.

    Attributes:
      tile: T [px]; m: number of tiles; pitch: accumulator row length size + T.
      params: (NF, 8 * 3) per item and edge e (vertex e -> e + 1): start x, y [px];
        direction x, y [px]; direction / |direction|^2 x, y [1/px]; edge-function coefficients
        of (pixel - start) x, y, signed so that the inside is positive (0 for a degenerate face,
        which has no inside).
      item: (M,) item (image * F + face) of each tile.
      col0, row0: (M,) pixel centre of the tile's top-left pixel [px].
      base: (M,) flat accumulator index of the tile's top-left pixel.
      offx, offy, offpix: (T^2, 1) column, row and flat offsets of the pixels in a tile.
      chunks: (start, stop) tile ranges processed together.
    """

    def __init__(self, uv: Tensor, faces: Tensor, size: int, cutoff: float) -> None:
        n, nv, nf, dev, dt = uv.shape[0], uv.shape[1], faces.shape[0], uv.device, uv.dtype
        # Corner k of every item as (3, NF) rows (item = image * F + face).
        self.corner = (faces.T[:, None, :] + nv * torch.arange(n, device=dev)[None, :, None]).reshape(3, n * nf)
        ux = uv[..., 0].reshape(-1).take(self.corner)  # (3, NF) [px]
        uy = uv[..., 1].reshape(-1).take(self.corner)
        lo = torch.stack([torch.minimum(torch.minimum(ux[0], ux[1]), ux[2]),
                          torch.minimum(torch.minimum(uy[0], uy[1]), uy[2])])  # (2, NF)
        hi = torch.stack([torch.maximum(torch.maximum(ux[0], ux[1]), ux[2]),
                          torch.maximum(torch.maximum(uy[0], uy[1]), uy[2])])
        # Pixel index k has its centre at k + 0.5: first / last index within the dilated box.
        first = torch.ceil((lo - cutoff - 0.5).clamp_(-1.0, size)).clamp_(0, size)
        last = torch.floor((hi + cutoff - 0.5).clamp_(-1.0, size)).clamp_(-1, size - 1)
        width = (last - first + 1).clamp_(min=0)  # (2, NF) window columns, rows
        # Tile size: fewest padded pixels (+ per-tile overhead), from a histogram of window sizes.
        wl = width.long()
        hist = torch.bincount(wl[0] * (size + 1) + wl[1], minlength=(size + 1) ** 2).view(size + 1, size + 1)
        cand = torch.tensor(_TILE_SIZES, device=dev, dtype=torch.float64)[:, None]
        span = torch.ceil(torch.arange(size + 1, device=dev, dtype=torch.float64) / cand)  # (C, size + 1)
        ntiles = torch.einsum("cx,cy,xy->c", span, span, hist.double())
        stats = torch.cat([ntiles, (~torch.isfinite(uv)).sum()[None].double()]).tolist()  # one host sync
        if stats[-1]:
            raise LearningError(f"projected vertices must be finite, got {int(stats[-1])} non-finite coordinates")
        best = min(range(len(_TILE_SIZES)), key=lambda i: stats[i] * (_TILE_SIZES[i] ** 2 + _TILE_OVERHEAD))
        ts, m = _TILE_SIZES[best], int(stats[best])
        self.tile, self.m, self.pitch = ts, m, size + ts
        if m == 0:
            return
        tiles_xy = torch.ceil(width / ts)  # (2, NF), exact small integers
        per_item = (tiles_xy[0] * tiles_xy[1]).long()
        item = torch.repeat_interleave(torch.arange(n * nf, device=dev), per_item, output_size=m)
        start = (torch.cumsum(per_item, 0) - per_item).to(dt)
        local = torch.arange(m, device=dev, dtype=dt) - start[item]
        tcols = tiles_xy[0][item]
        trow = torch.floor(local / tcols)  # exact: small integers
        tcol = local - trow * tcols
        img = torch.div(torch.arange(n * nf, device=dev), nf, rounding_mode="floor")
        item_base = img * self.pitch**2 + first[1].long() * self.pitch + first[0].long()
        self.item = item
        self.col0 = first[0][item].add_(tcol, alpha=ts).add_(0.5)
        self.row0 = first[1][item].add_(trow, alpha=ts).add_(0.5)
        self.base = item_base[item] + ((trow * self.pitch + tcol) * ts).long()
        dx, dy = ux.roll(-1, 0) - ux, uy.roll(-1, 0) - uy  # (3, NF) edge k: corner k -> k + 1
        inv_len2 = 1.0 / (dx * dx + dy * dy).clamp_min(torch.finfo(dt).tiny)
        orient = torch.sign(dx[0] * dy[1] - dy[0] * dx[1])  # (NF,) sign of the area
        self.params = torch.stack([ux, uy, dx, dy, dx * inv_len2, dy * inv_len2,
                                   -dy * orient, dx * orient]).view(24, n * nf)
        offset = torch.arange(ts * ts, device=dev)
        offx, offy = offset % ts, torch.div(offset, ts, rounding_mode="floor")
        self.offx, self.offy = offx.to(dt)[:, None], offy.to(dt)[:, None]
        self.offpix = (offy * self.pitch + offx)[:, None]
        step = max(_CHUNK_ELEMENTS.get(dev.type, _CHUNK_ELEMENTS_DEFAULT) // (3 * ts * ts), 1)
        self.chunks = [(i, min(i + step, m)) for i in range(0, m, step)]


def _chunk_geometry(plan: _Plan, lo: int, hi: int, sigma: float):
    """Tiles lo:hi as (3 edges, T^2, Mc) tensors and (T^2, Mc) pixel tensors.

    Returns:
      t: (3, T^2, Mc) nearest point on each edge = start + t * direction, t in [0, 1].
      rx, ry: (3, T^2, Mc) pixel centre - that point [px].
      d2: (3, T^2, Mc) squared distances to the edges [px^2]; d2min: (T^2, Mc) their minimum.
      inside: (T^2, Mc) bool; z: (T^2, Mc) d^2 / sigma capped at _Z_MAX.
      pix: (T^2, Mc) flat accumulator index.
    """
    p = plan.params.index_select(1, plan.item[lo:hi]).view(8, 3, 1, hi - lo)
    vx, vy, dx, dy, kx, ky, ex, ey = p.unbind(0)  # each (3, 1, Mc)
    wx = (plan.col0[lo:hi] + plan.offx) - vx  # (3, T^2, Mc): pixel centre - edge start
    wy = (plan.row0[lo:hi] + plan.offy) - vy
    edge = wx * ex
    edge.addcmul_(wy, ey)
    inside = edge.amin(0) > 0
    del edge
    t = wx * kx
    t.addcmul_(wy, ky).clamp_(0.0, 1.0)
    rx = wx.sub_(t * dx)
    ry = wy.sub_(t * dy)
    d2 = rx * rx
    d2.addcmul_(ry, ry)
    d2min = d2.amin(0)
    # exp(-z) past _Z_MAX would be subnormal (slow on CPUs); the cap changes D by < exp(-_Z_MAX).
    z = (d2min * (1.0 / sigma)).clamp_(max=_Z_MAX)
    pix = plan.base[lo:hi] + plan.offpix
    return t, rx, ry, d2, d2min, inside, z, pix


class _SoftSilhouetteFn(torch.autograd.Function):
    """(N, V, 2) pixel coordinates -> (N, size, size) soft silhouettes, hand-written backward.

    The accumulator holds prod_f (1 - D_f) per pixel: ``scatter_reduce_(prod)`` of
    1 - D = sigmoid(-delta z) was faster here than summing log(1 - D) with ``index_add_``, and
    it underflows only where I = 1 to working precision.
    """

    @staticmethod
    def forward(ctx, uv: Tensor, faces: Tensor, size: int, sigma: float, eps: float) -> Tensor:  # type: ignore[override]
        n, nv, _ = uv.shape
        plan = _Plan(uv, faces, size, cutoff_distance(sigma, eps))
        acc = uv.new_ones(n * plan.pitch**2)  # prod over faces of (1 - D), padded layout
        for lo, hi in plan.chunks if plan.m else ():
            _, _, _, _, _, inside, z, pix = _chunk_geometry(plan, lo, hi, sigma)
            e = torch.exp(-z)
            q = torch.where(inside, e, 1.0).div_(e.add_(1.0))  # 1 - D = sigmoid(-delta z)
            acc.scatter_reduce_(0, pix.view(-1), q.view(-1), "prod")
        ctx.plan, ctx.shape, ctx.sigma = plan, (n, nv, size), sigma
        ctx.save_for_backward(faces, acc)
        return 1.0 - acc.view(n, plan.pitch, plan.pitch)[:, :size, :size]

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        plan: _Plan = ctx.plan
        n, nv, size = ctx.shape
        faces, acc = ctx.saved_tensors
        if plan.m == 0:
            return None, None, None, None, None
        nf = faces.shape[0]
        # dL/dI * (1 - I) in the padded layout, 0 in the padding.
        gp = acc.new_zeros(n, plan.pitch, plan.pitch)
        gp[:, :size, :size] = grad * acc.view(n, plan.pitch, plan.pitch)[:, :size, :size]
        gp = gp.view(-1)
        g_tile = grad.new_empty(3, plan.m, 2)  # per tile, gradient on its 3 corners [px]
        for lo, hi in plan.chunks:
            t, rx, ry, d2, d2min, inside, z, pix = _chunk_geometry(plan, lo, hi, ctx.sigma)
            # dI/dx = (1 - I) D for x = delta z, so dL/d(d^2) = gp * delta * D / sigma.
            e = torch.exp(-z)
            signed_d = torch.where(inside, 1.0, -e).div_(e.add_(1.0))  # delta * sigmoid(delta z)
            g = gp.take(pix).mul_(signed_d).mul_(1.0 / ctx.sigma)  # (T^2, Mc)
            # Only the nearest edge carries the gradient (the first one on a tie).
            near = d2 == d2min
            near[1] &= ~near[0]
            near[2] &= ~(near[0] | near[1])
            w = near * g  # (3, T^2, Mc)
            wry = w * ry
            wrx = w.mul_(rx)
            r_sum = torch.stack([wrx.sum(1), wry.sum(1)], dim=-1)  # (3, Mc, 2)
            rt_sum = torch.stack([wrx.mul_(t).sum(1), wry.mul_(t).sum(1)], dim=-1)
            # Envelope theorem: d(d^2)/d start = -2 r (1 - t), d(d^2)/d end = -2 r t; vertex k
            # starts edge k and ends edge k - 1.
            g_tile[:, lo:hi] = ((rt_sum - r_sum) - rt_sum.roll(1, dims=0)).mul_(2.0)
        g_item = grad.new_zeros(3, n * nf, 2).index_add_(1, plan.item, g_tile)
        g_uv = grad.new_zeros(n * nv, 2).index_add_(0, plan.corner.view(-1), g_item.view(-1, 2))
        return g_uv.view(n, nv, 2), None, None, None, None


def soft_silhouette(vertices: Tensor, faces: Tensor, rotation: Tensor, lookat: Tensor, extent: Tensor,
                    size: int, sigma: float = DEFAULT_SIGMA, eps: float = DEFAULT_EPS) -> Tensor:
    """Soft silhouettes of B meshes (sharing ``faces``) from K orthographic cameras each.

    Args:
      vertices: (B, V, 3) [m], differentiable.
      faces: (F, 3) long vertex indices, shared by the batch.
      rotation, lookat, extent: (B, K, 3, 3), (B, K, 3) [m], (B, K) [m] (``camera_tensors``).
      size: image size [px].
      sigma: SoftRas sharpness [px^2]; ``sigma_from_ndc`` converts SoftRas' NDC values.
      eps: pairs with D < eps outside a face are skipped (SoftRas ``dist_eps``).

    Returns:
      (B, K, size, size) silhouettes in [0, 1].
    """
    _check_cameras(vertices, rotation, lookat, extent, size)
    if faces.dim() != 2 or faces.shape[1] != 3 or faces.dtype not in (torch.int64, torch.int32):
        raise LearningError(f"faces must be an (F, 3) integer tensor, got {faces.dtype} of shape {tuple(faces.shape)}")
    if faces.device != vertices.device:
        raise LearningError(f"faces are on {faces.device} but vertices on {vertices.device}; put both on one device")
    if not (isinstance(sigma, (int, float)) and sigma > 0 and math.isfinite(sigma)):
        raise LearningError(f"sigma must be a finite positive float [px^2], got {sigma!r}")
    if not (isinstance(eps, (int, float)) and 0 < eps < 0.5):
        raise LearningError(f"eps must be in (0, 0.5), got {eps!r}")
    b, nv = vertices.shape[:2]
    k = rotation.shape[1]
    faces = faces.long()
    if faces.numel():
        lo, hi = torch.aminmax(faces)
        if int(lo) < 0 or int(hi) >= nv:
            raise LearningError(f"faces index vertices 0..{nv - 1}, got indices from {int(lo)} to {int(hi)}")
    uv = project(vertices, rotation, lookat, extent, size).reshape(b * k, nv, 2)
    sil = _SoftSilhouetteFn.apply(uv, faces, size, float(sigma), float(eps))
    return sil.view(b, k, size, size)


class SoftRasterizer(torch.nn.Module):
    """``soft_silhouette`` with a fixed image size [px], sigma [px^2] and eps."""

    def __init__(self, size: int = DEFAULT_SIZE, sigma: float | None = None, eps: float = DEFAULT_EPS) -> None:
        super().__init__()
        if not isinstance(size, int) or size < 1:
            raise LearningError(f"size must be a positive int [px], got {size!r}")
        self.size = size
        self.sigma = sigma_from_ndc(DEFAULT_SIGMA_NDC, size) if sigma is None else float(sigma)
        self.eps = eps

    def forward(self, vertices: Tensor, faces: Tensor, rotation: Tensor, lookat: Tensor, extent: Tensor) -> Tensor:
        """(B, V, 3) [m] -> (B, K, size, size); see ``soft_silhouette``."""
        return soft_silhouette(vertices, faces, rotation, lookat, extent, self.size, self.sigma, self.eps)

    def extra_repr(self) -> str:
        return f"size={self.size}, sigma={self.sigma:g} px^2, eps={self.eps:g}"
