"""From a top-down silhouette image back to a tool polygon in metres (for judging imagined tools).

Each row's runs of foreground pixels become rectangles whose union is the exact pixel outline;
an orthographic top-down camera (``models.cameras``) maps pixels to metres. The outline is then
simplified by a quarter pixel to drop staircase vertices that carry no shape.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from models.cameras import OrthoCamera, tool_topdown_camera
from sim.errors import SpecError


def mask_to_polygon(mask: np.ndarray, camera: OrthoCamera | None = None, min_area_px: float = 2.0) -> BaseGeometry:
    """(H, W) bool silhouette from a top-down camera -> (Multi)Polygon in the camera's plane [m].

    Components smaller than ``min_area_px`` pixels are dropped as speckle. An empty mask gives an
    empty polygon, which the 2D check judges infeasible.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.shape[0] != mask.shape[1]:
        raise SpecError(f"silhouette must be a square (H, W) mask, got shape {mask.shape}")
    camera = camera or tool_topdown_camera()
    size = mask.shape[0]
    m = mask.astype(bool)
    padded = np.pad(m, ((0, 0), (1, 1)))
    d = np.diff(padded.astype(np.int8), axis=1)
    rows_s, cols_s = np.nonzero(d == 1)
    _rows_e, cols_e = np.nonzero(d == -1)
    if len(rows_s) == 0:
        return shapely.Polygon()
    # Runs come out row-major from both nonzero calls, so starts and ends pair up.
    u0, u1 = cols_s.astype(float), cols_e.astype(float)
    v0, v1 = rows_s.astype(float), rows_s + 1.0
    a = camera.unproject_plane(u0, v1, size)
    b = camera.unproject_plane(u1, v0, size)
    boxes = shapely.box(np.minimum(a[:, 0], b[:, 0]), np.minimum(a[:, 1], b[:, 1]),
                        np.maximum(a[:, 0], b[:, 0]), np.maximum(a[:, 1], b[:, 1]))
    poly = shapely.union_all(boxes)
    px = camera.metres_per_pixel(size)
    poly = shapely.simplify(poly, 0.25 * px)
    parts = [p for p in getattr(poly, "geoms", [poly]) if p.area >= min_area_px * px * px]
    if not parts:
        return shapely.Polygon()
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)
