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

Culling. SoftRas' kernel skips a (face, pixel) pair when the pixel is outside the face and
D < eps, i.e. d^2 >= sigma * ln(1/eps - 1), with eps = ``dist_eps`` = 1e-4 by default
(``SoftRasterizer``). Here a face is computed on its bounding box dilated by that cutoff
distance (0.97 px at the default sigma), which holds every pixel with D >= eps; each factor
left out raises prod (1 - D) and so lowers I, by less than eps. (SoftRas' reconstruction
example uses dist_eps = 1e-10, a 1.5 px cutoff; ``eps`` is a parameter.)

Algorithm (pure, vectorised torch; the same code on CPU and CUDA):
  1. project the vertices (autograd); one triangle per (image, face) "item";
  2. an item's window is its bounding box dilated by the cutoff and clamped to the image;
     windows are cut into tiles of at most 8 x 8 pixels and the tiles grouped by shape (a
     group of few tiles is computed padded to a larger shape, see ``_merge_shapes``);
  3. a group is computed in chunks as dense (3 edges, tile pixels, tiles) tensors in which
     the per-tile triangle broadcasts over the pixels, so nothing is gathered per pixel and a
     chunk's working set stays in the CPU's cache;
  4. 1 - D = sigmoid(-delta d^2 / sigma) is multiplied into the pixels with
     ``scatter_reduce_(prod)``, I = 1 - prod.
  The backward pass is hand-written (``_SoftSilhouetteFn``): for the logit x = delta d^2 /
  sigma, dI/dx = (1 - I) D, and by the envelope theorem d(d^2)/da = -2 r (1 - t),
  d(d^2)/db = -2 r t for the nearest edge a -> b, nearest point a + t (b - a) and r = c(p) -
  that point. The forward pass keeps these per-pixel factors, so the backward pass is one
  gather and one weighted sum per chunk; the projection's backward stays with autograd.

Why pure torch. The dense form costs F x pixels: 168 M (face, pixel) pairs for 32
silhouettes of a 1,280-face mesh at 64 x 64, about 67 s forward + backward on the 2-core
machine (extrapolated from 32 x 32). The tiled form computes 0.8 M pairs and takes 0.057 s
with one torch thread, 0.071 s with two (machine shared, load 3.4), about 1,200x less, so
there is no compiled extension to build (``benchmarks/bench_rasterizer.py``,
``docs/benchmarks/rasterizer.json``). What remains is bound by the number of tensor
operations (~45 per chunk) and memory traffic, which is why masks are float (bool tensors and
``torch.where`` ran 4-10x slower), gathers use ``index_select`` / ``take`` and sort keys are
int16. With OpenMP's default spinning waits instead of ``OMP_WAIT_POLICY=PASSIVE`` (which
``toolsynth`` sets), two threads on the shared machine were 5-20x slower than one.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from learning.errors import LearningError
from models.cameras import OrthoCamera

#: Image size of SoftRas' reconstruction experiments and of DESIGN §6's encoder views [px].
DEFAULT_SIZE = 64
#: SoftRas' sigma for silhouette reconstruction, in NDC^2 (``examples/recon/train.py`` SIGMA_VAL).
DEFAULT_SIGMA_NDC = 1e-4
#: SoftRas' ``dist_eps`` default (``SoftRasterizer``): pairs with D below it are skipped.
DEFAULT_EPS = 1e-4
#: Largest tile side [px]: windows up to this size are computed whole (at the default sigma a
#: 1,280-face, 0.5 m mesh has windows of 2-6 px at 64 px); at most 2 * _TILE_MAX^2 groups.
_TILE_MAX = 8
#: Fixed cost of one chunk in pixel-equivalents (measured: ~0.5 ms of op overhead against
#: ~45 ns per tile pixel, forward + backward, on the 2-core machine).
_CHUNK_COST_PX = 10_000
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
    rotation, lookat, extent = (x.to(dtype=vertices.dtype, device=vertices.device) for x in (rotation, lookat, extent))
    rel = vertices[:, None, :, :] - lookat[:, :, None, :]  # (B, K, V, 3)
    cam = rel @ rotation[:, :, :2, :].transpose(-1, -2)  # (B, K, V, 2): right, up [m]
    scale = (size / extent)[:, :, None]  # [px / m]
    return torch.stack([size / 2 + cam[..., 0] * scale, size / 2 - cam[..., 1] * scale], dim=-1)


#: Elements per (3 edges, pixels, tiles) work tensor of one chunk: on a CPU a chunk's working
#: set stays in cache (2**17: fastest of 2**15 .. 2**22 on the 2-core machine); a GPU takes
#: everything at once.
_CHUNK_ELEMENTS = {"cpu": 2**17}
_CHUNK_ELEMENTS_DEFAULT = 2**26


class _Group:
    """Tiles of one shape (``width`` x ``height`` pixels) as a slice of the plan's tiles.

    Attributes:
      offx, offy: (P, 1) column and row offsets [px] of the P = width * height tile pixels.
      offpix: (P, 1) their flat offsets in the accumulator (row length ``pitch``).
      chunks: (start, stop) tile ranges processed together.
    """

    def __init__(self, width: int, height: int, start: int, stop: int, pitch: int, like: Tensor) -> None:
        self.offx, self.offy, self.offpix = _tile_offsets(width, height, pitch, like.device, like.dtype)
        step = _chunk_tiles(width * height, like.device)
        self.chunks = [(i, min(i + step, stop)) for i in range(start, stop, step)]


def _chunk_tiles(pixels: int, device: torch.device) -> int:
    """Tiles of ``pixels`` pixels per chunk."""
    return max(_CHUNK_ELEMENTS.get(device.type, _CHUNK_ELEMENTS_DEFAULT) // (3 * pixels), 1)


def _merge_shapes(counts: list[int], device: torch.device) -> list[int]:
    """Shape key each tile shape is computed as: small groups join a larger shape.

    Every chunk costs a fixed ~45 tensor operations, about as much as _CHUNK_COST_PX pixels,
    so a group of few tiles is computed padded to a larger shape that exists anyway when the
    padding pixels cost less than the chunks saved. Keys are (width - 1) * _TILE_MAX + height - 1.
    """
    n = list(counts)
    target = list(range(len(counts)))

    def chunks(c: int, k: int) -> int:
        return -(-c // _chunk_tiles((k // _TILE_MAX + 1) * (k % _TILE_MAX + 1), device)) if c else 0

    present = sorted((k for k in range(len(n)) if n[k]), key=lambda k: n[k])
    for k in present:
        w, h = k // _TILE_MAX + 1, k % _TILE_MAX + 1
        best, best_gain = -1, 0.0
        for k2 in present:
            w2, h2 = k2 // _TILE_MAX + 1, k2 % _TILE_MAX + 1
            if k2 == k or not n[k2] or w2 < w or h2 < h:
                continue
            saved = chunks(n[k], k) + chunks(n[k2], k2) - chunks(n[k] + n[k2], k2)
            gain = saved * _CHUNK_COST_PX - n[k] * (w2 * h2 - w * h)
            if gain > best_gain:
                best, best_gain = k2, gain
        if best >= 0:
            n[best] += n[k]
            n[k] = 0
            target = [best if t == k else t for t in target]
    return target


@functools.lru_cache(maxsize=1024)
def _tile_offsets(width: int, height: int, pitch: int, device: torch.device, dtype: torch.dtype):
    offset = torch.arange(width * height, device=device)
    offx, offy = offset % width, torch.div(offset, width, rounding_mode="floor")
    return offx.to(dtype)[:, None], offy.to(dtype)[:, None], (offy * pitch + offx)[:, None]


class _Plan:
    """The pixels each (image, face) item can touch, as tiles grouped by shape.

    An item's window is its face's bounding box dilated by the cutoff and clamped to the
    image. Windows up to ``_TILE_MAX`` pixels wide and high are one tile; larger ones are cut
    into near-equal tiles no larger than that. Tiles of equal shape form a ``_Group`` that is
    computed as dense (3 edges, pixels, tiles) tensors, so no per-pixel index is gathered. A
    tile padded to a larger shape (``_merge_shapes``) also computes the exact, small D of its
    face just outside its window.

    Attributes:
      m: number of tiles; groups: list of ``_Group``.
      corner: (3, NF) vertex index (image * V + vertex) of corner k of every item.
      params: (8 * 3, NF) per edge k (corner k -> k + 1) and item: start x, y [px]; direction
        x, y [px]; direction / |direction|^2 x, y [1/px]; edge-function coefficients of
        (pixel - start) x, y, signed so that the inside is positive (0 for a degenerate face,
        which has no inside).
      item: (M,) item (image * F + face) of each tile, tiles sorted by group.
      vertex: (3, M) vertex index of corner k of every tile.
      col0, row0: (M,) centre of the tile's top-left pixel [px].
      pitch: row length and rows per image of the accumulator, size + _TILE_MAX: the pixels of
        a padded tile that fall past the image land in this margin.
      base: (M,) flat accumulator index (image * pitch^2 + row * pitch + column) of that pixel.
    """

    def __init__(self, uv: Tensor, faces: Tensor, size: int, cutoff: float) -> None:
        n, nv, nf, dev, dt = uv.shape[0], uv.shape[1], faces.shape[0], uv.device, uv.dtype
        corner = faces.T[:, None, :] + nv * torch.arange(n, device=dev)[None, :, None]
        self.corner = corner.reshape(3, n * nf).contiguous()
        ux = uv[..., 0].reshape(-1).take(self.corner)  # (3, NF) [px]
        uy = uv[..., 1].reshape(-1).take(self.corner)
        lo = torch.stack([torch.minimum(torch.minimum(ux[0], ux[1]), ux[2]),
                          torch.minimum(torch.minimum(uy[0], uy[1]), uy[2])])  # (2, NF)
        hi = torch.stack([torch.maximum(torch.maximum(ux[0], ux[1]), ux[2]),
                          torch.maximum(torch.maximum(uy[0], uy[1]), uy[2])])
        # Pixel index k has its centre at k + 0.5: first / last index within the dilated box.
        first = torch.ceil((lo - cutoff - 0.5).clamp_(-1.0, size)).clamp_(0, size)
        width = (torch.floor((hi + cutoff - 0.5).clamp_(-1.0, size)).clamp_(-1, size - 1) - first + 1).clamp_(min=0)
        ntile = torch.ceil(width / _TILE_MAX)  # (2, NF) tiles across, down (exact small integers)
        per_item = (ntile[0] * ntile[1]).long()
        stats = torch.cat([per_item.sum()[None], (~torch.isfinite(uv)).sum()[None]]).tolist()  # host sync
        if stats[1]:
            raise LearningError(f"projected vertices must be finite, got {stats[1]} non-finite coordinates")
        self.m, self.groups = m, groups = stats[0], []
        self.pitch = pitch = size + _TILE_MAX  # padded tiles end in the margin, never in the next row
        if m == 0:
            return
        # Tile j of an item: column j % across, row j // across; tile widths differ by <= 1 px.
        # (index_select and int16 sort keys: 5-8x faster on the CPU than x[idx] and int64 keys.)
        item = torch.repeat_interleave(torch.arange(n * nf, device=dev), per_item, output_size=m)
        j = torch.arange(m, device=dev).sub_((torch.cumsum(per_item, 0) - per_item).index_select(0, item)).to(dt)
        across, w_item, f_item = torch.cat([ntile, width, first]).index_select(1, item).view(3, 2, m)
        row = torch.floor(j / across[0])
        pos = torch.stack([j - row * across[0], row])  # (2, M) tile column, row in its window
        step = torch.floor(w_item / across)
        extra = w_item - step * across
        start = f_item + pos * step + torch.minimum(pos, extra)  # (2, M) first column, row [px index]
        tw = step + (pos < extra).to(dt)  # (2, M) tile width, height [px]
        # Shape key; tiles of split windows get keys of their own (+ _TILE_MAX^2): padding one
        # of them would overlap its neighbour tile and count the face twice there.
        key = ((tw[0] - 1) * _TILE_MAX + tw[1] - 1 + (across.prod(0) > 1) * _TILE_MAX**2).long()
        counts = torch.bincount(key, minlength=2 * _TILE_MAX**2).tolist()  # host sync
        target = _merge_shapes(counts[: _TILE_MAX**2], dev) + list(range(_TILE_MAX**2, 2 * _TILE_MAX**2))
        key = torch.tensor(target, device=dev).index_select(0, key).to(torch.int16)
        order = torch.argsort(key, stable=True)
        counts = torch.bincount(key, minlength=2 * _TILE_MAX**2).tolist()
        self.item = item.index_select(0, order)
        self.vertex = self.corner.index_select(1, self.item)  # (3, M) vertex of each tile corner
        start = start.index_select(1, order)
        self.col0, self.row0 = start[0] + 0.5, start[1] + 0.5
        img_base = torch.arange(n, device=dev).mul_(pitch * pitch).repeat_interleave(nf).index_select(0, self.item)
        self.base = img_base + start[1].long() * pitch + start[0].long()
        lo_tile = 0
        for k, c in enumerate(counts):
            if c:
                k %= _TILE_MAX**2
                groups.append(_Group(k // _TILE_MAX + 1, k % _TILE_MAX + 1, lo_tile, lo_tile + c, pitch, uv))
                lo_tile += c
        dx, dy = ux.roll(-1, 0) - ux, uy.roll(-1, 0) - uy  # (3, NF) edge k: corner k -> k + 1
        inv_len2 = 1.0 / (dx * dx + dy * dy).clamp_min(torch.finfo(dt).tiny)
        orient = torch.sign(dx[0] * dy[1] - dy[0] * dx[1])  # (NF,) sign of the area
        self.params = torch.stack([ux, uy, dx, dy, dx * inv_len2, dy * inv_len2,
                                   -dy * orient, dx * orient]).view(24, n * nf)


def _chunk_geometry(plan: _Plan, group: _Group, lo: int, hi: int, sigma: float):
    """Tiles lo:hi of one group as (3 edges, P, Mc) tensors and (P, Mc) pixel tensors.

    Masks are 0/1 floats: comparisons written into float outputs and arithmetic blends ran
    4-10x faster on the CPU than bool tensors and ``torch.where``.

    Returns:
      t: (3, P, Mc) nearest point on each edge = start + t * direction, t in [0, 1].
      rx, ry: (3, P, Mc) pixel centre - that point [px].
      d2: (3, P, Mc) squared distances to the edges [px^2]; d2min: (P, Mc) their minimum.
      inside: (P, Mc) 1.0 inside the face, else 0.0.
      z: (P, Mc) d^2 / sigma, capped at _Z_MAX.
      pix: (P, Mc) flat pixel index.
    """
    p = plan.params.index_select(1, plan.item[lo:hi]).view(8, 3, 1, hi - lo)
    vx, vy, dx, dy, kx, ky, ex, ey = p.unbind(0)  # each (3, 1, Mc)
    wx = (plan.col0[lo:hi] + group.offx) - vx  # (3, P, Mc): pixel centre - edge start
    wy = (plan.row0[lo:hi] + group.offy) - vy
    edge = wx * ex
    edge.addcmul_(wy, ey)
    emin = edge.amin(0)
    del edge
    inside = torch.gt(emin, 0.0, out=emin.new_empty(emin.shape))
    t = wx * kx
    t.addcmul_(wy, ky).clamp_(0.0, 1.0)
    rx = wx.sub_(t * dx)
    ry = wy.sub_(t * dy)
    d2 = rx * rx
    d2.addcmul_(ry, ry)
    d2min = d2.amin(0)
    # exp(-z) past _Z_MAX would be subnormal (slow on CPUs); the cap changes D by < exp(-_Z_MAX).
    z = (d2min * (1.0 / sigma)).clamp_(max=_Z_MAX)
    pix = plan.base[lo:hi] + group.offpix
    return t, rx, ry, d2, d2min, inside, z, pix


def _gradient_factor(t: Tensor, rx: Tensor, ry: Tensor, d2: Tensor, d2min: Tensor, inside: Tensor, r: Tensor,
                     sigma: float) -> Tensor:
    """(2, 3, P, Mc): dI/d(corner k, x / y) per tile pixel, divided by (1 - I).

    dI/dx = (1 - I) D for the logit x = delta z, so dI/d(d^2) = (1 - I) delta D / sigma with
    delta D = r + inside - 1. By the envelope theorem d(d^2)/d start = -2 r (1 - t) and
    d(d^2)/d end = -2 r t for the nearest edge only (the first one on a tie; ties are common
    where a shared vertex is nearest); corner k starts edge k and ends edge k - 1. ``d2`` and
    ``r`` are overwritten.
    """
    signed_d = r.add_(inside).sub_(1.0).mul_(-2.0 / sigma)  # with the -2 of d(d^2)/d corner
    w = torch.eq(d2, d2min, out=d2)
    w[1].sub_(w[1] * w[0])
    w[2].mul_((w[0] + w[1]).neg_().add_(1.0))
    w.mul_(signed_d)
    end = w * t
    start = w.sub_(end)
    a = d2.new_empty(2, *d2.shape)
    for c, rc in enumerate((rx, ry)):
        torch.mul(start, rc, out=a[c])
        b = end.mul_(rc) if c else end * rc  # end is not needed after the last coordinate
        a[c, 0].add_(b[2])  # corner k ends edge k - 1
        a[c, 1].add_(b[0])
        a[c, 2].add_(b[1])
    return a


class _SoftSilhouetteFn(torch.autograd.Function):
    """(N, V, 2) pixel coordinates -> (N, size, size) soft silhouettes, hand-written backward.

    The accumulator holds prod_f (1 - D_f) per pixel: ``scatter_reduce_(prod)`` of
    1 - D = sigmoid(-delta z) was faster here than summing log(1 - D) with ``index_add_``, and
    it underflows only where I = 1 to working precision. The forward pass also stores, per
    tile pixel and corner, the factor of the gradient that does not depend on dL/dI, so the
    backward pass is one gather and one weighted sum per chunk.
    """

    @staticmethod
    def forward(ctx, uv: Tensor, faces: Tensor, size: int, sigma: float, eps: float) -> Tensor:  # type: ignore[override]
        n, nv, _ = uv.shape
        plan = _Plan(uv, faces, size, cutoff_distance(sigma, eps))
        acc = uv.new_ones(n * plan.pitch**2)  # prod over faces of (1 - D), rows padded to the pitch
        need_grad = ctx.needs_input_grad[0]
        saved = []
        for group in plan.groups:
            for lo, hi in group.chunks:
                t, rx, ry, d2, d2min, inside, z, pix = _chunk_geometry(plan, group, lo, hi, sigma)
                r = torch.sigmoid(z)  # D outside = 1 - r, D inside = r
                q = torch.add(1.0, r, alpha=-2.0).mul_(inside).add_(r)  # 1 - D
                acc.scatter_reduce_(0, pix.view(-1), q.view(-1), "prod")
                if need_grad:
                    saved.append((_gradient_factor(t, rx, ry, d2, d2min, inside, r, sigma), pix))
        ctx.plan, ctx.shape, ctx.saved = plan, (n, nv, size), saved
        ctx.save_for_backward(acc)
        return 1.0 - acc.view(n, plan.pitch, plan.pitch)[:, :size, :size]

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        plan: _Plan = ctx.plan
        n, nv, size = ctx.shape
        (acc,) = ctx.saved_tensors
        if plan.m == 0:
            return grad.new_zeros(n, nv, 2), None, None, None, None
        pitch = plan.pitch
        gp = acc.new_zeros(n, pitch, pitch)
        gp[:, :size, :size] = grad * acc.view(n, pitch, pitch)[:, :size, :size]  # dL/dI * (1 - I)
        gp = gp.view(-1)
        g_corner = grad.new_empty(3, plan.m, 2)  # per tile corner, gradient [px]
        chunks = [c for group in plan.groups for c in group.chunks]
        for (lo, hi), (a, pix) in zip(chunks, ctx.saved):
            g_corner[:, lo:hi] = torch.sum(a * gp.take(pix), dim=2).permute(1, 2, 0)
        g_uv = grad.new_zeros(n * nv, 2).index_add_(0, plan.vertex.view(-1), g_corner.view(-1, 2))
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
