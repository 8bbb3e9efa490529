"""Orthographic cameras shared by the MuJoCo renderer and the soft rasterizer.

Every camera in toolsynth is orthographic, so one pixel always covers the same metric size
whatever the depth: tool size is observable from pixels (DESIGN §3) and a silhouette can be
turned back into a polygon in metres. The same ``OrthoCamera`` record places a camera in MJCF
(``mjcf_attributes``) and projects points for the rasterizer (``project``), so the two
renderers agree by construction.

Pixel convention: column u grows to the image right, row v grows downwards, pixel (i, j) has
its centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.errors import ModelError

#: Tool views: 12 views around the tool at 30° elevation, every 30° of azimuth. The paper
#: renders 12 views (appendix A) without giving them; SoftRas/NMR use 30° elevation and a
#: regular azimuth ring (Kato et al. 2018), which we follow with 12 instead of 24 stops.
TOOL_VIEW_ELEVATION = math.radians(30.0)
TOOL_VIEW_AZIMUTHS = tuple(math.radians(30.0 * k) for k in range(12))
N_TOOL_VIEWS = len(TOOL_VIEW_AZIMUTHS)
#: Metric field of view of every tool camera [m]: frames the largest tool (0.70 m long) in
#: any view with a margin, 0.75 m / 128 px = 5.9 mm per pixel.
TOOL_VIEW_EXTENT = 0.75
#: Distance of a camera from its look-at point [m]; irrelevant to an orthographic image,
#: only keeps the scene between the clipping planes.
CAMERA_DISTANCE = 2.0
#: Task camera: top-down over the workspace and the strip behind the boundary (DESIGN §3).
TASK_VIEW_CENTER = (0.0, 0.15)
TASK_VIEW_EXTENT = 1.0  # [m] -> 7.8 mm per pixel at 128 px
IMAGE_SIZE = 128  # paper appendix A: all images are 128 x 128


@dataclass(frozen=True)
class OrthoCamera:
    """An orthographic camera.

    Attributes:
      lookat: (3,) point at the image centre [m].
      rotation: (3, 3) rows are the camera's right, up and backward axes in the world.
      extent: vertical (and horizontal: images are square) field of view [m].
      name: MJCF camera name.
    """

    lookat: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...]
    extent: float
    name: str

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9):
            raise ModelError(f"OrthoCamera.rotation must be a 3x3 orthonormal matrix, got {self.rotation!r}")
        if not self.extent > 0:
            raise ModelError(f"OrthoCamera.extent must be positive [m], got {self.extent!r}")

    @staticmethod
    def orbit(azimuth: float, elevation: float, lookat: tuple[float, float, float], extent: float,
              name: str) -> OrthoCamera:
        """A camera looking at ``lookat`` from azimuth/elevation [rad].

        Azimuth 0 looks from -y (the robot's side) towards +y; positive azimuth turns the camera
        counter-clockwise seen from above. Elevation pi/2 is straight down with +y up in the image.
        """
        ce, se = math.cos(elevation), math.sin(elevation)
        back = np.array([ce * math.sin(azimuth), -ce * math.cos(azimuth), se])
        if abs(se) > 1 - 1e-9:
            right = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
        else:
            right = np.cross(-back, [0.0, 0.0, 1.0])
            right /= np.linalg.norm(right)
        up = np.cross(back, right)
        rot = tuple(tuple(float(v) for v in row) for row in (right, up, back))
        return OrthoCamera(tuple(float(v) for v in lookat), rot, float(extent), name)  # type: ignore[arg-type]

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=float)

    def metres_per_pixel(self, size: int = IMAGE_SIZE) -> float:
        return self.extent / size

    def project(self, points: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
        """World points (..., 3) [m] -> (..., 3): column u, row v [px] and depth [m, larger is nearer]."""
        p = np.asarray(points, dtype=float) - np.asarray(self.lookat)
        cam = p @ self.matrix.T
        s = size / self.extent
        return np.stack([size / 2 + cam[..., 0] * s, size / 2 - cam[..., 1] * s, cam[..., 2]], axis=-1)

    def unproject_plane(self, u: np.ndarray, v: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
        """Pixel coordinates -> world (x, y) on the plane through ``lookat`` (top-down cameras only)."""
        m = self.matrix
        if not np.allclose(m[2], [0, 0, 1]):
            raise ModelError(f"unproject_plane needs a top-down camera; {self.name} looks along {-m[2]}")
        s = self.extent / size
        a = (np.asarray(u, dtype=float) - size / 2) * s
        b = (size / 2 - np.asarray(v, dtype=float)) * s
        xy = a[..., None] * m[0, :2] + b[..., None] * m[1, :2]
        return xy + np.asarray(self.lookat[:2])

    def mjcf_attributes(self) -> dict[str, object]:
        """Attributes for ``worldbody.add('camera', **attrs)``."""
        m = self.matrix
        pos = np.asarray(self.lookat) + CAMERA_DISTANCE * m[2]
        return {
            "name": self.name,
            "pos": pos.tolist(),
            "xyaxes": np.concatenate([m[0], m[1]]).tolist(),
            "projection": "orthographic",
            "fovy": self.extent,
        }


def tool_cameras(lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[OrthoCamera, ...]:
    """The 12 tool views (``view00`` .. ``view11``) of appendix A at a fixed metric scale."""
    return tuple(
        OrthoCamera.orbit(az, TOOL_VIEW_ELEVATION, lookat, TOOL_VIEW_EXTENT, f"view{k:02d}")
        for k, az in enumerate(TOOL_VIEW_AZIMUTHS)
    )


def tool_topdown_camera(lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> OrthoCamera:
    """Top-down tool view used for the 2D check of imagined tools (+y up in the image)."""
    return OrthoCamera.orbit(0.0, math.pi / 2, lookat, TOOL_VIEW_EXTENT, "tool_top")


def task_camera() -> OrthoCamera:
    """Top-down task camera over the workspace, 1.0 m / 128 px."""
    return OrthoCamera.orbit(0.0, math.pi / 2, (*TASK_VIEW_CENTER, 0.0), TASK_VIEW_EXTENT, "task_top")
