"""The two views' projections: :class:`Camera`, a pinhole camera for the 3D view, and
:class:`TopDown`, the top-down view's world -> pixel mapping. World units are cells, pixels
have their centres at integer coordinates (column, row)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

AZIMUTH = -105.0
"""Default 3D camera direction seen from the world's centre, degrees counter-clockwise from east
(the video's 3D view and the recordings' viewer camera)."""
ELEVATION = 58.0
"""Default 3D camera height angle above the floor, degrees."""
FOV = 40.0
"""Default vertical field of view, degrees."""

@dataclass(frozen=True)
class Camera:
    """A pinhole camera in OpenCV's convention.

    Camera axes: x right, y down, z forward (along ``target - eye``), with world z up. A world
    point ``p`` maps to ``c = R (p - eye)`` and the pixel ``(f c_x / c_z + cx, f c_y / c_z + cy)``
    where ``f = (height / 2) / tan(fov / 2)`` and ``(cx, cy) = ((width - 1) / 2,
    (height - 1) / 2)``; pixel (i, j) has its centre at integer coordinates (column i, row j).
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fov: float
    """Vertical field of view, degrees."""
    width: int
    height: int

    def __post_init__(self):
        fwd = np.asarray(self.target, dtype=np.float64) - np.asarray(self.eye, dtype=np.float64)
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) < 1e-9:  # looking straight down: north is up in the image
            right = np.array([1.0, 0.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        object.__setattr__(self, "_R", np.stack([right, down, fwd]))
        object.__setattr__(self, "_eye", np.asarray(self.eye, dtype=np.float64))

    @property
    def focal(self) -> float:
        return (self.height / 2.0) / math.tan(math.radians(self.fov) / 2.0)

    @property
    def principal(self) -> tuple[float, float]:
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) world -> camera rotation; rows are the camera's right, down, forward."""
        return self._R.copy()

    def to_camera(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return (p - self._eye) @ self._R.T

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """((N, 2) pixel coordinates (u right, v down), (N,) depth along the view axis)."""
        c = self.to_camera(points)
        f = self.focal
        cx, cy = self.principal
        z = c[:, 2]
        return np.stack([f * c[:, 0] / z + cx, f * c[:, 1] / z + cy], axis=1), z

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) world-frame direction of each pixel's ray, scaled so its camera-z is 1."""
        f = self.focal
        cx, cy = self.principal
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        cam = np.stack([(u - cx) / f, (v - cy) / f, np.ones_like(u)], axis=-1)
        return cam @ self._R  # R^T applied to row vectors

    @classmethod
    def fit(cls, world_w: float, world_h: float, width: int, height: int, azimuth: float = AZIMUTH,
            elevation: float = ELEVATION, fov: float = FOV, margin: float = 0.04, top: float = 1.0) -> "Camera":
        """A camera at ``azimuth``/``elevation`` (degrees) whose view holds the whole world (floor
        and cubes of height ``top``) with ``margin`` (fraction of the image) around it, centred."""
        return _fit_camera(float(world_w), float(world_h), int(width), int(height), float(azimuth),
                           float(elevation), float(fov), float(margin), float(top))

    @classmethod
    def _fit(cls, world_w: float, world_h: float, width: int, height: int, azimuth: float = AZIMUTH,
            elevation: float = ELEVATION, fov: float = FOV, margin: float = 0.04, top: float = 1.0) -> "Camera":
        """:meth:`fit` without the cache: centre the box, then scale the distance, until it fills
        the image."""
        az, el = math.radians(azimuth), math.radians(elevation)
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        target = np.array([world_w / 2.0, world_h / 2.0, 0.0])
        corners = np.array([[x, y, z] for x in (0, world_w) for y in (0, world_h) for z in (0, top)], dtype=np.float64)
        dist = 2.0 * max(world_w, world_h)
        cam = None
        for _ in range(30):
            cam = cls(tuple(target + dist * direction), tuple(target), fov, width, height)
            uv, _ = cam.project(corners)
            cx, cy = cam.principal
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            centre = (lo + hi) / 2.0
            need = max((hi[0] - lo[0]) / (width * (1 - 2 * margin)), (hi[1] - lo[1]) / (height * (1 - 2 * margin)))
            shift = centre - np.array([cx, cy])
            if abs(need - 1.0) < 1e-4 and np.all(np.abs(shift) < 0.05):
                break
            # move the target across the image plane to centre the box, then scale the distance
            depth = float(np.linalg.norm(cam.to_camera(target[None])[0]))
            r = cam.rotation
            target = target + (shift[0] * r[0] + shift[1] * r[1]) * depth / cam.focal
            dist *= need ** 0.9
        return cam


@functools.lru_cache(maxsize=64)
def _fit_camera(*args) -> Camera:
    return Camera._fit(*args)


@dataclass(frozen=True)
class TopDown:
    """The top-down view's mapping: world (x, y) -> pixel ``(ox + x s, oy + (H - y) s)``."""

    scale: float
    """Pixels per cell."""
    ox: float
    oy: float
    world_h: float

    def project(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.stack([self.ox + p[:, 0] * self.scale, self.oy + (self.world_h - p[:, 1]) * self.scale], axis=1)

    @classmethod
    def fit(cls, world_w: float, world_h: float, width: int, height: int, margin: int = 6) -> "TopDown":
        s = min((width - 2 * margin) / world_w, (height - 2 * margin) / world_h)
        return cls(s, (width - s * world_w) / 2.0 - 0.5, (height - s * world_h) / 2.0 - 0.5, float(world_h))

