"""Headless video of episodes: a top-down view and a 3D perspective view, drawn with OpenCV
and encoded as H.264 mp4.

Frames (BGR uint8) carry a text band on top (episode, backend, step, move and its optimal
moves, both backends' readings, outcome) and below it the views, alone or side by side
(top-down left, 3D right). An episode of T steps gives ``T * frames_per_step + 1`` frames
(one per state, plus in-between frames while the agent moves) and ``hold_frames`` more of its
final state.

* **Top-down**: north up, one cell = ``scale`` pixels; single obstacles and walls in their
  colours, the expert's path, the agent's trail, the rays and their hit points.
* **3D**: a pinhole camera (:class:`Camera`) looking down at the world's centre. The static
  scene (floor, grid, path, markers, unit cubes with faces shaded by a fixed light, drawn in
  depth order) is drawn once per episode with OpenCV together with a depth map; rays, trail,
  hit points and the sphere (resting on the floor, z = radius) are drawn per frame with a
  depth test against it, so a cube in front hides what is behind it.
* **Encoding**: PyAV's libx264, yuv420p, ``+faststart`` (the moov atom first, so players can
  start before the download ends), constant quality ``crf``. Without PyAV, OpenCV's ``mp4v``
  writer (MPEG-4 Part 2, which browsers do not play) with a logged warning. Width and height
  must be even (yuv420p halves the chroma planes). Files are written to a temporary name and
  renamed into place; nothing is left behind on failure.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from numba import njit

from gridnav.directions import NAMES
from gridnav.errors import ConfigError, GridnavError

from gridnav.files import AtomicFile, check_out_path
from .scene import COLORS, Track, reading_colors

log = logging.getLogger(__name__)

VIEWS = ("topdown", "3d", "both")
RAY_SETS = ("own", "grid", "physics", "both")
ENCODERS = ("auto", "pyav", "opencv")

LIGHT = np.array([-0.45, -0.30, 0.84]) / np.linalg.norm([-0.45, -0.30, 0.84])
"""Unit vector toward the light (world frame): from the south-west, high up."""
AMBIENT, DIFFUSE = 0.45, 0.55
"""Face shade = AMBIENT + DIFFUSE * max(0, normal . LIGHT), times the base colour."""


def shade(normal) -> float:
    """Brightness factor of a face with outward ``normal`` (world frame)."""
    return AMBIENT + DIFFUSE * max(0.0, float(np.dot(np.asarray(normal, dtype=np.float64), LIGHT)))


def bgr(rgb) -> tuple[int, int, int]:
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


class VideoError(GridnavError):
    """The video could not be encoded."""


@dataclass(frozen=True)
class VideoConfig:
    """What a video shows and how it is encoded. Validated on construction."""

    view: str = "both"
    """``topdown``, ``3d`` or ``both`` (side by side: top-down left, 3D right)."""
    width: int = 960
    """Frame width, pixels (even)."""
    height: int = 480
    """Frame height, pixels (even), text band included."""
    fps: float = 10.0
    """Frames per second of the file."""
    frames_per_step: int = 1
    """Frames per move: 1 shows each state once; more adds in-between frames of the motion."""
    hold_frames: int = 5
    """Extra frames of each episode's final state."""
    rays: str = "own"
    """Which rays to draw: ``own`` (the backend the episode ran on), ``grid``, ``physics`` or
    ``both`` (the grid's wide, the physics' as a thin dark core over them). Rays are coloured by
    reading (red 0 .. green 8+); where the backends disagree they are drawn wider in cyan."""
    crf: int = 23
    """libx264 constant-quality factor (0 lossless .. 51 worst)."""
    preset: str = "ultrafast"
    """libx264 speed preset. ``ultrafast`` (about 2 ms a 640x480 frame on one core) keeps
    rendering + encoding above 200 frames/s; ``superfast`` / ``veryfast`` give files about half
    / a third the size at 1.5x / 2x the encoding time."""
    threads: int = 1
    """Encoder threads (0: libx264 decides)."""
    encoder: str = "auto"
    """``auto`` (PyAV, else OpenCV with a warning), ``pyav`` or ``opencv``."""
    azimuth: float = -105.0
    """3D camera direction seen from the world's centre, degrees counter-clockwise from east
    (-90: the camera stands south of the world and looks north)."""
    elevation: float = 58.0
    """3D camera height angle above the floor, degrees."""
    fov: float = 40.0
    """3D camera vertical field of view, degrees."""

    def __post_init__(self):
        if self.view not in VIEWS:
            raise ConfigError("view", self.view, "one of " + ", ".join(VIEWS))
        if self.rays not in RAY_SETS:
            raise ConfigError("rays", self.rays, "one of " + ", ".join(RAY_SETS))
        if self.encoder not in ENCODERS:
            raise ConfigError("encoder", self.encoder, "one of " + ", ".join(ENCODERS))
        for name, lo in (("width", 64), ("height", 64)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo or v > 8192 or v % 2:
                raise ConfigError(name, v, f"an even integer in [{lo}, 8192]")
        if isinstance(self.fps, bool) or not isinstance(self.fps, (int, float)) or not 0 < self.fps <= 240:
            raise ConfigError("fps", self.fps, "a number in (0, 240]")
        for name, lo, hi in (("frames_per_step", 1, 120), ("hold_frames", 0, 10000), ("crf", 0, 51), ("threads", 0, 64)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ConfigError(name, v, f"an integer in [{lo}, {hi}]")
        if not 5.0 <= float(self.elevation) <= 90.0:
            raise ConfigError("elevation", self.elevation, "a number of degrees in [5, 90]")
        if not 10.0 <= float(self.fov) <= 120.0:
            raise ConfigError("fov", self.fov, "a number of degrees in [10, 120]")

    @property
    def band(self) -> int:
        """Height of the text band, pixels."""
        return max(36, min(60, int(round(self.height * 0.12))))

    def view_sizes(self) -> list[tuple[str, int, int]]:
        """(view, width, height) of each view, left to right."""
        h = self.height - self.band
        if self.view == "both":
            half = self.width // 2
            return [("topdown", half, h), ("3d", self.width - half, h)]
        return [(self.view, self.width, h)]


# ----------------------------------------------------------------------------- cameras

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
    def fit(cls, world_w: float, world_h: float, width: int, height: int, azimuth: float = -105.0,
            elevation: float = 52.0, fov: float = 40.0, margin: float = 0.04, top: float = 1.0) -> "Camera":
        """A camera at ``azimuth``/``elevation`` (degrees) whose view holds the whole world (floor
        and cubes of height ``top``) with ``margin`` (fraction of the image) around it, centred."""
        return _fit_camera(float(world_w), float(world_h), int(width), int(height), float(azimuth),
                           float(elevation), float(fov), float(margin), float(top))

    @classmethod
    def _fit(cls, world_w: float, world_h: float, width: int, height: int, azimuth: float = -105.0,
            elevation: float = 52.0, fov: float = 40.0, margin: float = 0.04, top: float = 1.0) -> "Camera":
        """A camera at ``azimuth``/``elevation`` (degrees) whose view holds the whole world (floor
        and cubes of height ``top``) with ``margin`` (fraction of the image) around it, centred."""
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


# ----------------------------------------------------------------------------- kernels

@njit(cache=True)
def _blend(img, zb, x, y, z, b, g, r, a, write_depth):
    if a >= 1.0:
        img[y, x, 0] = b
        img[y, x, 1] = g
        img[y, x, 2] = r
    else:
        img[y, x, 0] = np.uint8(img[y, x, 0] * (1.0 - a) + b * a + 0.5)
        img[y, x, 1] = np.uint8(img[y, x, 1] * (1.0 - a) + g * a + 0.5)
        img[y, x, 2] = np.uint8(img[y, x, 2] * (1.0 - a) + r * a + 0.5)
    if write_depth and a > 0.5:
        zb[y, x] = z


@njit(cache=True)
def _line(img, zb, x0, y0, z0, x1, y1, z1, b, g, r, hw, bias):
    """An anti-aliased segment of half-width ``hw`` px with round caps, drawn where its depth
    (interpolated perspective-correctly from z0, z1) is not behind ``zb`` (+ bias * depth)."""
    h, w = zb.shape
    dx = x1 - x0
    dy = y1 - y0
    l2 = dx * dx + dy * dy
    iz0 = 1.0 / z0
    iz1 = 1.0 / z1
    steep = abs(dy) > abs(dx)
    if steep:
        a0, a1, da, db, b0 = y0, y1, dy, dx, x0
    else:
        a0, a1, da, db, b0 = x0, x1, dx, dy, y0
    slope = db / da if da != 0.0 else 0.0
    span = hw * math.sqrt(1.0 + slope * slope) + 1.5
    lo = int(math.floor(min(a0, a1) - hw - 1.0))
    hi = int(math.ceil(max(a0, a1) + hw + 1.0))
    lim_a = h - 1 if steep else w - 1
    lim_b = w - 1 if steep else h - 1
    if lo < 0:
        lo = 0
    if hi > lim_a:
        hi = lim_a
    for ia in range(lo, hi + 1):
        ac = min(max(float(ia), min(a0, a1)), max(a0, a1))
        bc = b0 + (ac - a0) * slope
        blo = int(math.floor(bc - span))
        bhi = int(math.ceil(bc + span))
        if blo < 0:
            blo = 0
        if bhi > lim_b:
            bhi = lim_b
        for ib in range(blo, bhi + 1):
            if steep:
                x, y = ib, ia
            else:
                x, y = ia, ib
            if l2 > 1e-12:
                t = ((x - x0) * dx + (y - y0) * dy) / l2
                t = min(max(t, 0.0), 1.0)
            else:
                t = 0.0
            px = x0 + t * dx - x
            py = y0 + t * dy - y
            d = math.sqrt(px * px + py * py)
            a = hw + 0.5 - d
            if a <= 0.0:
                continue
            if a > 1.0:
                a = 1.0
            z = 1.0 / ((1.0 - t) * iz0 + t * iz1)
            if z > zb[y, x] * (1.0 + bias):
                continue
            _blend(img, zb, x, y, z, b, g, r, a, False)


@njit(cache=True)
def _disc(img, zb, cx, cy, z, rad, b, g, r, bias):
    """A flat anti-aliased disc of radius ``rad`` px at depth z (depth tested)."""
    h, w = zb.shape
    for y in range(max(0, int(cy - rad - 1)), min(h - 1, int(cy + rad + 1)) + 1):
        for x in range(max(0, int(cx - rad - 1)), min(w - 1, int(cx + rad + 1)) + 1):
            d = math.sqrt((x - cx) ** 2 + (y - cy) ** 2)
            a = rad + 0.5 - d
            if a <= 0.0 or z > zb[y, x] * (1.0 + bias):
                continue
            _blend(img, zb, x, y, z, b, g, r, min(a, 1.0), False)


@njit(cache=True)
def _sphere(img, zb, cx, cy, zc, rad_px, rad_w, b, g, r, lx, ly, lz, amb, dif):
    """A shaded sphere: screen centre (cx, cy), centre depth zc, radius rad_px on screen and
    rad_w in world units; light (lx, ly, lz) in camera axes. Depth tested per pixel: where
    a cube hides it, it shows through at 40 % opacity."""
    h, w = zb.shape
    for y in range(max(0, int(cy - rad_px - 1)), min(h - 1, int(cy + rad_px + 1)) + 1):
        for x in range(max(0, int(cx - rad_px - 1)), min(w - 1, int(cx + rad_px + 1)) + 1):
            nx = (x - cx) / rad_px
            ny = (y - cy) / rad_px
            rho = math.sqrt(nx * nx + ny * ny)
            a = (1.0 - rho) * rad_px + 0.5
            if a <= 0.0:
                continue
            nz2 = 1.0 - min(rho * rho, 1.0)
            nz = -math.sqrt(nz2)
            z = zc + rad_w * nz
            ghost = z > zb[y, x]  # behind a cube: drawn faintly, so the agent is never lost
            lam = nx * lx + ny * ly + nz * lz
            s = amb + dif * max(lam, 0.0)
            # a small highlight (Blinn, viewer along -z)
            hx, hy, hz = lx, ly, lz - 1.0
            hn = math.sqrt(hx * hx + hy * hy + hz * hz)
            spec = max((nx * hx + ny * hy + nz * hz) / hn, 0.0) ** 24 * 0.35
            cb = min(255.0, b * s + 255.0 * spec)
            cg = min(255.0, g * s + 255.0 * spec)
            cr = min(255.0, r * s + 255.0 * spec)
            _blend(img, zb, x, y, z, cb, cg, cr, min(a, 1.0) * (0.4 if ghost else 1.0), False)


@njit(cache=True)
def _shadow(img, rays, eye, visible_floor, px, py, rad, strength, cx, cy, rpx):
    """Darken floor pixels within ``rad`` world units of (px, py) (a soft contact shadow);
    a pixel's floor point is where its ray meets z = 0."""
    h, w = visible_floor.shape
    for y in range(max(0, int(cy - rpx - 2)), min(h - 1, int(cy + rpx + 2)) + 1):
        for x in range(max(0, int(cx - rpx - 2)), min(w - 1, int(cx + rpx + 2)) + 1):
            if not visible_floor[y, x]:
                continue
            t = -eye[2] / rays[y, x, 2]
            dx = eye[0] + t * rays[y, x, 0] - px
            dy = eye[1] + t * rays[y, x, 1] - py
            d = math.sqrt(dx * dx + dy * dy) / rad
            if d >= 1.0:
                continue
            k = 1.0 - strength * (1.0 - d * d)
            for c in range(3):
                img[y, x, c] = np.uint8(img[y, x, c] * k)


# ----------------------------------------------------------------------------- static layers

def _solid(h: int, w: int, rgb) -> np.ndarray:
    """An (h, w, 3) BGR image of one colour (filled row by row: a 3-byte broadcast is slow)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = np.tile(np.array(bgr(rgb), np.uint8), (w, 1))
    return img


def _poly(img, pts, color, shift=4, aa=True):
    p = np.rint(np.asarray(pts) * (1 << shift)).astype(np.int32)
    import cv2

    cv2.fillConvexPoly(img, p, color, cv2.LINE_AA if aa else cv2.LINE_8, shift)


def _polyline(img, pts, color, thickness=1, closed=False, shift=4):
    import cv2

    p = np.rint(np.asarray(pts) * (1 << shift)).astype(np.int32)
    cv2.polylines(img, [p], closed, color, thickness, cv2.LINE_AA, shift)


def _polylines(img, segs, color, thickness=1, shift=4):
    """Many open polylines ((K, n, 2) points) in one call."""
    import cv2

    p = np.rint(np.asarray(segs) * (1 << shift)).astype(np.int32)
    cv2.polylines(img, list(p), False, color, thickness, cv2.LINE_AA, shift)


def _circle_pts(cx, cy, r, n=32):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def _face_list(track: Track, eye) -> list[tuple[float, int, np.ndarray, np.ndarray, tuple]]:
    """Visible cube faces as (cube distance, axis, (4, 3) corners, normal, base colour),
    cubes far to near, faces of one cube in any order (a cube's visible faces never overlap)."""
    occ = track.episode.world.occupancy
    h, w = occ.shape
    ex, ey, ez = eye
    out = []
    for (x, y), is_wall in zip(track.obstacles, track.is_wall):
        x, y = int(x), int(y)
        color = COLORS["wall"] if is_wall else COLORS["obstacle"]
        d = math.dist((x + 0.5, y + 0.5, 0.5), eye)
        faces = []
        if ez > 1.0:
            faces.append((2, np.array([[x, y, 1], [x + 1, y, 1], [x + 1, y + 1, 1], [x, y + 1, 1]], float), (0, 0, 1)))
        if ex > x + 1 and not (x + 1 < w and occ[y, x + 1]):
            faces.append((0, np.array([[x + 1, y, 0], [x + 1, y + 1, 0], [x + 1, y + 1, 1], [x + 1, y, 1]], float), (1, 0, 0)))
        if ex < x and not (x - 1 >= 0 and occ[y, x - 1]):
            faces.append((0, np.array([[x, y, 0], [x, y + 1, 0], [x, y + 1, 1], [x, y, 1]], float), (-1, 0, 0)))
        if ey > y + 1 and not (y + 1 < h and occ[y + 1, x]):
            faces.append((1, np.array([[x, y + 1, 0], [x + 1, y + 1, 0], [x + 1, y + 1, 1], [x, y + 1, 1]], float), (0, 1, 0)))
        if ey < y and not (y - 1 >= 0 and occ[y - 1, x]):
            faces.append((1, np.array([[x, y, 0], [x + 1, y, 0], [x + 1, y, 1], [x, y, 1]], float), (0, -1, 0)))
        for axis, corners, normal in faces:
            out.append((d, axis, corners, np.array(normal, float), color))
    out.sort(key=lambda f: -f[0])
    return out


RIM_HEIGHT = 0.4
"""Height of the low fence drawn along the world's edge (where edge rays end), world units."""
RIM_WIDTH = 0.12


def _rim_faces(W: int, H: int, eye):
    """Faces of the fence around the world: (inner faces seen from inside, drawn before the
    cubes; outer faces and tops of the near sides, drawn after them)."""
    ex, ey, ez = eye
    h, t = RIM_HEIGHT, RIM_WIDTH
    color = COLORS["rim"]
    far, near = [], []
    # (axis, plane of the inner face, inner normal sign, span along the other axis)
    for axis, c, sign in ((1, 0.0, 1), (1, float(H), -1), (0, 0.0, 1), (0, float(W), -1)):
        lo, hi = (-t, W + t) if axis == 1 else (-t, H + t)
        e = ey if axis == 1 else ex
        inner_visible = (e - c) * sign > 0
        cp = c if inner_visible else c - sign * t
        def quad(cp, z0, z1):
            if axis == 1:
                return np.array([[lo, cp, z0], [hi, cp, z0], [hi, cp, z1], [lo, cp, z1]], float)
            return np.array([[cp, lo, z0], [cp, hi, z0], [cp, hi, z1], [cp, lo, z1]], float)
        normal = np.zeros(3)
        normal[axis] = sign if inner_visible else -sign
        face = (0.0, axis, quad(cp, 0.0, h), normal, color)
        if inner_visible:
            far.append(face)
        else:
            near.append(face)
        if ez > h:
            a, b = sorted((c, c - sign * t))
            if axis == 1:
                top = np.array([[lo, a, h], [hi, a, h], [hi, b, h], [lo, b, h]], float)
            else:
                top = np.array([[a, lo, h], [b, lo, h], [b, hi, h], [a, hi, h]], float)
            (far if inner_visible else near).append((0.0, 2, top, np.array([0.0, 0.0, 1.0]), color))
    return far, near


@njit(cache=True)
def _depth_kernel(ids, planes, rays, eye, out):
    """Camera depth of each pixel from the id of the surface it shows: -2 nothing (inf), -1 the
    floor (z = 0), k >= 0 face k on the plane ``coord[planes[k, 0]] == planes[k, 1]``."""
    h, w = ids.shape
    for y in range(h):
        for x in range(w):
            k = ids[y, x]
            if k == -2:
                out[y, x] = np.inf
            elif k == -1:
                out[y, x] = (0.0 - eye[2]) / rays[y, x, 2]
            else:
                a = int(planes[k, 0])
                out[y, x] = (planes[k, 1] - eye[a]) / rays[y, x, a]


@dataclass
class _Layer3D:
    camera: Camera
    image: np.ndarray
    depth: np.ndarray
    rays: np.ndarray
    """(H, W, 3) each pixel's world-frame ray (camera-z 1)."""
    floor_visible: np.ndarray
    light_cam: np.ndarray


_RAYS_CACHE: dict = {}


def _pixel_rays(cam: Camera) -> np.ndarray:
    key = (cam.eye, cam.target, cam.fov, cam.width, cam.height)
    if key not in _RAYS_CACHE:
        if len(_RAYS_CACHE) > 8:
            _RAYS_CACHE.clear()
        _RAYS_CACHE[key] = cam.pixel_rays().astype(np.float32)
    return _RAYS_CACHE[key]


def _static_3d(track: Track, cam: Camera) -> _Layer3D:
    """The episode's static scene from ``cam``, drawn in depth order (fence far sides, cubes far
    to near, fence near sides): colour image (BGR), depth map (camera z of the surface each pixel
    shows; inf where nothing), each pixel's ray and where the floor is visible."""
    import cv2

    world = track.episode.world
    H, W = world.occupancy.shape
    img = _solid(cam.height, cam.width, COLORS["background"])
    ids = np.full((cam.height, cam.width), -2, np.int32)  # -2 nothing, -1 floor, k face k
    floor = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
    fuv, _ = cam.project(floor)
    _poly(img, fuv, bgr(COLORS["floor"]))
    _poly(ids, fuv, -1, aa=False)
    segs = [[[x, 0, 0], [x, H, 0]] for x in range(1, W)] + [[[0, y, 0], [W, y, 0]] for y in range(1, H)]
    if segs:
        uv, _ = cam.project(np.array(segs, float).reshape(-1, 3))
        _polylines(img, uv.reshape(-1, 2, 2), bgr(COLORS["grid"]))
    _polyline(img, fuv, bgr(COLORS["border"]), 2, closed=True)
    path = np.column_stack([track.expert_path + 0.5, np.full(len(track.expert_path), 0.005)])
    if len(path) > 1:
        uv, _ = cam.project(path)
        _polyline(img, uv, bgr(COLORS["expert"]), 2)
    for key, cell in (("start", world.start), ("goal", world.goal)):
        ring = _circle_pts(cell[0] + 0.5, cell[1] + 0.5, 0.38)
        uv, _ = cam.project(np.column_stack([ring, np.full(len(ring), 0.004)]))
        _poly(img, uv, bgr(COLORS[key]))
        _polyline(img, uv, (40, 40, 40), 1, closed=True)
    far_rim, near_rim = _rim_faces(W, H, cam.eye)
    faces = far_rim + _face_list(track, cam.eye) + near_rim
    planes = np.zeros((max(len(faces), 1), 2))
    if faces:
        fixed = np.rint(cam.project(np.concatenate([f[2] for f in faces]))[0] * 16).astype(np.int32).reshape(-1, 4, 2)
        aa, l8 = cv2.LINE_AA, cv2.LINE_8
        shades: dict = {}
        for k, (_, axis, corners, normal, color) in enumerate(faces):
            key = (tuple(normal), color)
            if key not in shades:
                sh = shade(normal)
                fill = tuple(int(round(c * sh)) for c in bgr(color))
                shades[key] = fill, tuple(int(c * 0.55) for c in fill)
            fill, edge = shades[key]
            q = fixed[k]
            cv2.fillConvexPoly(img, q, fill, aa, 4)
            cv2.polylines(img, [q], True, edge, 1, aa, 4)
            cv2.fillConvexPoly(ids, q, k, l8, 4)
            planes[k] = (axis, corners[0, axis])
    # depth of each pixel: where its ray meets the plane of the face (or floor) it shows
    rays = _pixel_rays(cam)
    depth = np.empty(ids.shape, np.float32)
    _depth_kernel(ids, planes, rays, np.asarray(cam.eye, dtype=np.float64), depth)
    light_cam = cam.rotation @ LIGHT
    return _Layer3D(cam, img, depth, rays, ids == -1, light_cam)


def _static_topdown(track: Track, td: TopDown, width: int, height: int) -> np.ndarray:
    import cv2

    world = track.episode.world
    H, W = world.occupancy.shape
    img = _solid(height, width, COLORS["background"])
    s = td.scale
    corners = td.project([[0, 0], [W, 0], [W, H], [0, H]])
    _poly(img, corners, bgr(COLORS["floor"]), aa=False)
    segs = [[[x, 0], [x, H]] for x in range(1, W)] + [[[0, y], [W, y]] for y in range(1, H)]
    if segs:
        _polylines(img, td.project(np.array(segs, float).reshape(-1, 2)).reshape(-1, 2, 2), bgr(COLORS["grid"]))
    for (x, y), is_wall in zip(track.obstacles, track.is_wall):
        c = td.project([[x, y + 1]])[0]
        _poly(img, [c, c + (s, 0), c + (s, s), c + (0, s)], bgr(COLORS["wall"] if is_wall else COLORS["obstacle"]), aa=False)
    _polyline(img, corners, bgr(COLORS["border"]), 2, closed=True)
    if len(track.expert_path) > 1:
        _polyline(img, td.project(track.expert_path + 0.5), bgr(COLORS["expert"]), max(1, int(s / 10)))
    for key, cell in (("start", world.start), ("goal", world.goal)):
        c = td.project([[cell[0] + 0.5, cell[1] + 0.5]])[0]
        ring = _circle_pts(c[0], c[1], 0.38 * s)
        _poly(img, ring, bgr(COLORS[key]))
        _polyline(img, ring, (40, 40, 40), 1, closed=True)
    return img


# ----------------------------------------------------------------------------- frames

@dataclass
class _FrameState:
    track: Track
    index: int
    total: int
    step: int
    """The state whose rays and readings are shown."""
    position: np.ndarray
    """The agent's centre in this frame."""
    final: bool


def frames_per_episode(steps: int, config: VideoConfig) -> int:
    """Frames an episode of ``steps`` moves gives."""
    return steps * config.frames_per_step + 1 + config.hold_frames


def frame_count(tracks: Sequence[Track], config: VideoConfig) -> int:
    return sum(frames_per_episode(t.steps, config) for t in tracks)


def _schedule(track: Track, index: int, total: int, config: VideoConfig) -> Iterator[_FrameState]:
    k = config.frames_per_step
    for s in range(track.steps + 1):
        yield _FrameState(track, index, total, s, track.positions[s], s == track.steps)
        if s < track.steps:
            for j in range(1, k):
                yield _FrameState(track, index, total, s, track.position_at(s, j / k), False)
    for _ in range(config.hold_frames):
        yield _FrameState(track, index, total, track.steps, track.positions[-1], True)


def _ray_sets(track: Track, which: str):
    """The RaySets to draw, grid first."""
    own = track.own_rays()
    if which == "own":
        return [own]
    if which == "grid":
        return [track.grid]
    if which == "physics":
        return [track.physics] if track.physics is not None else [track.grid]
    return [r for r in (track.grid, track.physics) if r is not None]


_CHAR_W: list = []


def _text_width(text: str, scale: float) -> float:
    """Width of ``text`` in FONT_HERSHEY_SIMPLEX at ``scale`` (per-character widths, cached)."""
    import cv2

    if not _CHAR_W:
        lut = np.full(256, 20.0)
        for c in range(32, 127):
            lut[c] = cv2.getTextSize(chr(c) * 10, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)[0][0] / 10.0
        _CHAR_W.append(lut)
    return scale * float(_CHAR_W[0][np.frombuffer(text.encode("ascii", "replace"), np.uint8)].sum())


def _fit_text(img, text, org, scale, color, max_w):
    """putText, shrunk so the line fits in ``max_w`` pixels."""
    import cv2

    tw = _text_width(text, scale)
    if tw > max_w:
        scale *= max_w / tw
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def _band(state: _FrameState, width: int, height: int) -> np.ndarray:
    """The text band: episode, backend, step, move (optimal moves) and outcome; then the grid
    and physics readings of the shown state, with the directions that disagree."""
    import cv2

    t = state.track
    ep = t.episode
    img = _solid(height, width, COLORS["panel"])
    s = state.step
    fs = 0.42 if height < 48 else 0.48
    lines = 3 if height >= 48 else 2
    line_h = height / lines
    head = f"episode {state.index + 1}/{state.total}  {t.backend}  step {s}/{t.steps}"
    if s < t.steps:
        head += f"  move {t.move_text(s)}"
    outcome = f"outcome: {ep.outcome}" if state.final else "running"
    color_out = (120, 220, 120) if ep.outcome == "success" else (90, 110, 240)
    font = cv2.FONT_HERSHEY_SIMPLEX
    tw = int(math.ceil(_text_width(outcome, fs)))
    y1 = int(line_h * 0.78)
    cv2.putText(img, outcome, (width - tw - 8, y1), font, fs, color_out if state.final else (180, 180, 180), 1,
                cv2.LINE_AA)
    _fit_text(img, head, (8, y1), fs, bgr(COLORS["text"]), width - tw - 28)
    rows = [("grid", t.grid.readings[s])]
    if t.physics is not None:
        rows.append(("physics", t.physics.readings[s]))
    for k, (name, r) in enumerate(rows[: lines - 1]):
        fmt = "{:.0f}" if name == "grid" else "{:.2f}"
        text = f"{name:<8}" + "  ".join(f"{NAMES[i]} {fmt.format(r[i])}" for i in range(8))
        if name != "grid" and t.disagree[s].any():
            text += "   disagree: " + " ".join(NAMES[i] for i in range(8) if t.disagree[s, i])
        _fit_text(img, text, (8, int(line_h * (k + 1) + line_h * 0.72)), fs * 0.92, (215, 215, 215), width - 16)
    return img


@njit(cache=True)
def _lines(img, zb, seg, col, hw, bias):
    """Draw segments ``seg[k] = (u0, v0, z0, u1, v1, z1)`` with colours ``col[k]`` (BGR) and
    half-widths ``hw[k]``."""
    for k in range(seg.shape[0]):
        _line(img, zb, seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3], seg[k, 4], seg[k, 5],
              col[k, 0], col[k, 1], col[k, 2], hw[k], bias)


@njit(cache=True)
def _discs(img, zb, pts, col, rad, bias):
    """Draw discs at ``pts[k] = (u, v, z)`` with colours ``col[k]`` and radii ``rad[k]`` px."""
    for k in range(pts.shape[0]):
        _disc(img, zb, pts[k, 0], pts[k, 1], pts[k, 2], rad[k], col[k, 0], col[k, 1], col[k, 2], bias)


@dataclass
class _RayDraw:
    """One ray set of one track, projected for one view: per state s, 8 segments."""

    seg: np.ndarray
    """(S, 8, 6) u0 v0 z0 u1 v1 z1."""
    col: np.ndarray
    """(S, 8, 3) BGR float."""
    hw: np.ndarray
    """(S, 8) half-widths, px."""


def _ray_colors(track: Track, rays) -> tuple[np.ndarray, np.ndarray]:
    col = reading_colors(rays.readings)[..., ::-1].astype(np.float64)
    col[track.disagree] = bgr(COLORS["disagree"])
    return col, np.where(track.disagree, 1.8, 1.0)


class _Renderer:
    """Draws the frames of one configuration into one reused buffer; keeps each episode's
    static layers and projections."""

    def __init__(self, config: VideoConfig):
        self.config = config
        self.sizes = config.view_sizes()
        self.frame = np.empty((config.height, config.width, 3), np.uint8)
        self._track = None
        self._views: list = []
        self._band_key = None
        self._flat_zb: dict = {}

    def _prepare(self, track: Track):
        if self._track is track:
            return
        cfg = self.config
        H, W = track.episode.world.occupancy.shape
        self._views = []
        x0 = 0
        both = len(_ray_sets(track, cfg.rays)) > 1
        for view, w, h in self.sizes:
            out = self.frame[cfg.band:, x0:x0 + w]
            x0 += w
            rays = []
            if view == "topdown":
                td = TopDown.fit(W, H, w, h)
                static = _static_topdown(track, td, w, h)
                if (h, w) not in self._flat_zb:
                    self._flat_zb[(h, w)] = np.full((h, w), np.float32(3e38))
                zb = self._flat_zb[(h, w)]
                hw = max(0.8, td.scale / 18.0)
                for rs in _ray_sets(track, cfg.rays):
                    o = td.project(rs.origins)
                    e = td.project(rs.ends.reshape(-1, 2)).reshape(-1, 8, 2)
                    seg = np.concatenate([np.broadcast_to(o[:, None, :], e.shape), np.ones(e.shape[:2] + (1,)),
                                          e, np.ones(e.shape[:2] + (1,))], axis=2)
                    col, wf = _ray_colors(track, rs)
                    if both and rs is track.physics:  # drawn over the grid rays: a thin dark core
                        col, wf = col * 0.5, np.full_like(wf, 0.45)
                    rays.append(_RayDraw(np.ascontiguousarray(seg), col, hw * wf))
                trail = np.column_stack([td.project(track.positions), np.ones(track.states)])
                self._views.append(dict(view=view, out=out, static=static, zb=zb, td=td, rays=rays, trail=trail,
                                        hw=hw, px=td.scale))
            else:
                cam = Camera.fit(W, H, w, h, cfg.azimuth, cfg.elevation, cfg.fov)
                layer = _static_3d(track, cam)
                r = track.radius
                centre_uv, centre_z = cam.project(np.column_stack([track.positions, np.full(track.states, r)]))
                hw = max(0.9, cam.focal * 0.035 / float(np.median(centre_z)))
                for rs in _ray_sets(track, cfg.rays):
                    ouv, oz = cam.project(np.column_stack([rs.origins, np.full(len(rs.origins), r)]))
                    pts = rs.ends.reshape(-1, 2)
                    euv, ez = cam.project(np.column_stack([pts, np.full(len(pts), r)]))
                    S = len(rs.origins)
                    seg = np.concatenate([np.broadcast_to(ouv[:, None, :], (S, 8, 2)),
                                          np.broadcast_to(oz[:, None, None], (S, 8, 1)),
                                          euv.reshape(S, 8, 2), ez.reshape(S, 8, 1)], axis=2)
                    col, wf = _ray_colors(track, rs)
                    if both and rs is track.physics:  # drawn over the grid rays: a thin dark core
                        col, wf = col * 0.5, np.full_like(wf, 0.45)
                    rays.append(_RayDraw(np.ascontiguousarray(seg), col, hw * wf))
                tuv, tz = cam.project(np.column_stack([track.positions, np.full(track.states, 0.01)]))
                self._views.append(dict(view=view, out=out, static=layer.image, zb=layer.depth, layer=layer, cam=cam,
                                        eye=np.asarray(cam.eye, dtype=np.float64),
                                        rays=rays, trail=np.column_stack([tuv, tz]), hw=hw))
        self._track = track

    def render(self, state: _FrameState) -> np.ndarray:
        """The frame for ``state``, in the renderer's buffer (overwritten by the next call)."""
        cfg = self.config
        self._prepare(state.track)
        band_key = (id(state.track), state.index, state.step, state.final)
        if band_key != self._band_key:
            self.frame[: cfg.band] = _band(state, cfg.width, cfg.band)
            self._band_key = band_key
        for v in self._views:
            np.copyto(v["out"], v["static"])
            if v["view"] == "topdown":
                self._draw_topdown(v, state)
            else:
                self._draw_3d(v, state)
        return self.frame

    @staticmethod
    def _dynamic(v, state, trail_now, bias, hit_dz):
        """Trail up to ``trail_now`` (u, v, z), then the rays of the shown state and their hits."""
        s = state.step
        trail = np.vstack([v["trail"][: s + 1], trail_now[None]])
        tc = bgr(COLORS["trail"])
        n = len(trail) - 1
        seg = [np.column_stack([trail[:-1], trail[1:]])]
        col = [np.tile(np.array(tc, float), (n, 1))]
        hw = [np.full(n, v["hw"])]
        for rd in v["rays"]:
            seg.append(rd.seg[s])
            col.append(rd.col[s])
            hw.append(rd.hw[s])
        seg, col, hw = np.concatenate(seg), np.concatenate(col), np.concatenate(hw)
        _lines(v["out"], v["zb"], seg, col, hw, bias)
        hits = seg[n:, 3:6].copy()
        hits[:, 2] -= hit_dz
        _discs(v["out"], v["zb"], hits, col[n:], np.maximum(2.0, hw[n:] * 2.4), bias)

    def _draw_topdown(self, v, state: _FrameState) -> None:
        td = v["td"]
        t = state.track
        c = td.project(state.position[None])[0]
        self._dynamic(v, state, np.array([c[0], c[1], 1.0]), 1.0, 0.0)
        ac = [float(k) for k in bgr(COLORS["agent"])]
        rad = t.radius * td.scale
        _disc(v["out"], v["zb"], c[0], c[1], 1.0, rad, 40.0, 40.0, 40.0, 1.0)
        _disc(v["out"], v["zb"], c[0], c[1], 1.0, rad - 1.2, ac[0], ac[1], ac[2], 1.0)

    def _draw_3d(self, v, state: _FrameState) -> None:
        layer: _Layer3D = v["layer"]
        cam = v["cam"]
        t = state.track
        r = t.radius
        px, py = float(state.position[0]), float(state.position[1])
        cuv, cz = cam.project([[px, py, r], [px, py, 0.01]])
        rpx = cam.focal * r / cz[0]
        img = v["out"]
        _shadow(img, layer.rays, v["eye"], layer.floor_visible, px, py, r * 1.05, 0.45,
                cuv[1, 0], cuv[1, 1], rpx * 1.4)
        self._dynamic(v, state, np.array([cuv[1, 0], cuv[1, 1], cz[1]]), 2e-3, 0.02)
        ac = [float(k) for k in bgr(COLORS["agent"])]
        lc = layer.light_cam
        _sphere(img, v["zb"], cuv[0, 0], cuv[0, 1], cz[0], rpx, r, ac[0], ac[1], ac[2], lc[0], lc[1], lc[2], 0.35, 0.75)


def _frames(tracks: Sequence[Track], config: VideoConfig) -> Iterator[np.ndarray]:
    """Frames in one reused buffer (each is overwritten by the next)."""
    renderer = _Renderer(config)
    for i, track in enumerate(tracks):
        for state in _schedule(track, i, len(tracks), config):
            yield renderer.render(state)


def render_frames(tracks: Sequence[Track], config: VideoConfig = VideoConfig()) -> Iterator[np.ndarray]:
    """The video's frames (BGR uint8, ``config.height x config.width``), episode after episode."""
    for frame in _frames(tracks, config):
        yield frame.copy()


def render_frame(track: Track, step: int, config: VideoConfig = VideoConfig(), index: int = 0, total: int = 1,
                 final: bool | None = None) -> np.ndarray:
    """One frame of ``track`` at state ``step`` (a picture for docs and tests)."""
    fin = step >= track.steps if final is None else final
    return _Renderer(config).render(_FrameState(track, index, total, step, track.positions[step], fin)).copy()


def camera_for(track: Track, config: VideoConfig = VideoConfig()) -> Camera:
    """The 3D view's camera for ``track`` under ``config``."""
    H, W = track.episode.world.occupancy.shape
    w, h = [(w, h) for v, w, h in config.view_sizes() if v == "3d"][0] if config.view != "topdown" else (config.width, config.height - config.band)
    return Camera.fit(W, H, w, h, config.azimuth, config.elevation, config.fov)


def topdown_for(track: Track, config: VideoConfig = VideoConfig()) -> TopDown:
    H, W = track.episode.world.occupancy.shape
    w, h = [(w, h) for v, w, h in config.view_sizes() if v == "topdown"][0] if config.view != "3d" else (config.width, config.height - config.band)
    return TopDown.fit(W, H, w, h)


def view_origin(config: VideoConfig, view: str) -> tuple[int, int]:
    """(x, y) pixel offset of ``view``'s top-left corner in the frame."""
    x = 0
    for v, w, _ in config.view_sizes():
        if v == view:
            return x, config.band
        x += w
    raise ConfigError("view", view, "a view present in config.view")


# ----------------------------------------------------------------------------- encoding

class _PyAVWriter:
    codec = "h264"

    def __init__(self, path: Path, config: VideoConfig):
        import av

        self.container = av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"})
        rate = Fraction(config.fps).limit_denominator(1001)
        self.stream = self.container.add_stream("libx264", rate=rate)
        self.stream.width = config.width
        self.stream.height = config.height
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.thread_count = config.threads
        self.stream.options = {"crf": str(config.crf), "preset": config.preset}
        self.n = 0
        w, h = config.width, config.height
        self.yuv = np.empty((h * 3 // 2, w), np.uint8)
        self.frame = av.VideoFrame(w, h, "yuv420p")
        planes = self.frame.planes
        # libx264 copies each picture in ``encode``, so one frame can be refilled every time
        self.reuse = (planes[0].line_size == w and planes[1].line_size == w // 2 and planes[2].line_size == w // 2)
        self.parts = (self.yuv[:h], self.yuv[h:h + h // 4], self.yuv[h + h // 4:])

    def write(self, frame_bgr: np.ndarray) -> None:
        import av
        import cv2

        cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2YUV_I420, dst=self.yuv)
        if self.reuse:
            f = self.frame
            for plane, part in zip(f.planes, self.parts):
                plane.update(part)
        else:
            f = av.VideoFrame.from_ndarray(self.yuv, format="yuv420p")
        f.pts = self.n
        self.n += 1
        for pkt in self.stream.encode(f):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode(None):
            self.container.mux(pkt)
        self.container.close()

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # the file is removed anyway
            pass


class _OpenCVWriter:
    codec = "mpeg4"

    def __init__(self, path: Path, config: VideoConfig):
        import cv2

        self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(config.fps),
                                      (config.width, config.height))
        if not self.writer.isOpened():
            raise VideoError(f"out: OpenCV could not open an mp4v writer for {str(path)!r}")

    def write(self, frame_bgr: np.ndarray) -> None:
        self.writer.write(frame_bgr)

    def close(self) -> None:
        self.writer.release()

    def abort(self) -> None:
        self.writer.release()


def _open_writer(path: Path, config: VideoConfig):
    if config.encoder in ("auto", "pyav"):
        try:
            import av  # noqa: F401
        except ImportError:
            if config.encoder == "pyav":
                raise VideoError("encoder: PyAV is not installed (pip install av)") from None
            log.warning("PyAV is not installed (pip install av): writing MPEG-4 Part 2 with OpenCV's mp4v "
                        "writer; browsers will not play it")
            return _OpenCVWriter(path, config)
        return _PyAVWriter(path, config)
    return _OpenCVWriter(path, config)


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    frames: int
    width: int
    height: int
    fps: float
    codec: str
    """``h264`` (PyAV) or ``mpeg4`` (the OpenCV fallback)."""


def write_video(tracks: Sequence[Track], path, config: VideoConfig = VideoConfig(),
                progress: Callable[[int, int], None] | None = None) -> VideoInfo:
    """Render ``tracks`` (see :func:`viz.scene.build_track`) to an mp4 at ``path``, atomically.
    ``progress(done, total)`` is called with frame counts."""
    path = check_out_path(path, ".mp4")
    if not tracks:
        raise ConfigError("tracks", len(tracks), "at least one episode")
    total = frame_count(tracks, config)
    n = 0
    with AtomicFile(path, ".mp4") as tmp:
        writer = _open_writer(tmp, config)
        codec = writer.codec
        try:
            for frame in _frames(tracks, config):
                writer.write(frame)
                n += 1
                if progress is not None and (n % 25 == 0 or n == total):
                    progress(n, total)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    return VideoInfo(path, n, config.width, config.height, float(config.fps), codec)
