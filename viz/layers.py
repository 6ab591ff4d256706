"""The static layers of a frame, drawn once per episode with OpenCV: the top-down map (floor,
grid, an inflated map's added cells in a lighter tint, obstacles and walls, the expert's path,
start and goal) and the 3D scene (the same on the floor, then unit cubes and the fence along the
world's edge, faces shaded by a fixed light, in depth order) with its depth map, which the
per-frame layers are depth tested against."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera, TopDown
from .raster import surface_depth
from .scene import COLORS, Track, bgr, raw_obstacles

LIGHT = np.array([-0.45, -0.30, 0.84]) / np.linalg.norm([-0.45, -0.30, 0.84])
"""Unit vector toward the light (world frame): from the south-west, high up."""
AMBIENT, DIFFUSE = 0.45, 0.55
"""Face shade = AMBIENT + DIFFUSE * max(0, normal . LIGHT), times the base colour."""
GRID_MIN_PX = 4.0
"""The cell lines are drawn only where a cell is at least this many pixels wide (a map of
hundreds of cells a side fits its frame at a pixel or two a cell: its lines would hide the floor)."""
EDGE_MIN_PX = 6.0
"""The cubes' dark face edges are drawn only where a cell is at least this many pixels wide."""
MARKER_MIN_PX = 4.0
"""The least radius of the start and goal markers (and the agent), pixels, so they stay visible
on a large map."""


def cell_pixels(cam: Camera) -> float:
    """How many pixels one world unit spans at the 3D camera's target (the world's centre)."""
    return cam.focal / float(np.linalg.norm(np.subtract(cam.target, cam.eye)))


def shade(normal) -> float:
    """Brightness factor of a face with outward ``normal`` (world frame)."""
    return AMBIENT + DIFFUSE * max(0.0, float(np.dot(np.asarray(normal, dtype=np.float64), LIGHT)))


def solid(h: int, w: int, rgb) -> np.ndarray:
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
    occ = raw_obstacles(track.episode.world)  # the cubes' own cells (an inflated map's raw obstacles)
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


@dataclass
class Layer3D:
    """The static 3D scene of one episode seen from one camera."""

    camera: Camera
    image: np.ndarray
    """(H, W, 3) BGR colour image."""
    depth: np.ndarray
    """(H, W) float32 camera z of the surface each pixel shows (inf where nothing)."""
    rays: np.ndarray
    """(H, W, 3) each pixel's world-frame ray (camera-z 1)."""
    floor_visible: np.ndarray
    """(H, W) True where the pixel shows the floor."""
    light_cam: np.ndarray
    """(3,) unit vector toward the light, camera axes."""


_RAYS_CACHE: dict = {}


def _pixel_rays(cam: Camera) -> np.ndarray:
    key = (cam.eye, cam.target, cam.fov, cam.width, cam.height)
    if key not in _RAYS_CACHE:
        if len(_RAYS_CACHE) > 8:
            _RAYS_CACHE.clear()
        _RAYS_CACHE[key] = cam.pixel_rays().astype(np.float32)
    return _RAYS_CACHE[key]


def static_3d(track: Track, cam: Camera) -> Layer3D:
    """The episode's static scene from ``cam``, drawn in depth order (fence far sides, cubes far
    to near, fence near sides): colour image (BGR), depth map (camera z of the surface each pixel
    shows; inf where nothing), each pixel's ray and where the floor is visible."""
    import cv2

    world = track.episode.world
    H, W = world.occupancy.shape
    img = solid(cam.height, cam.width, COLORS["background"])
    ids = np.full((cam.height, cam.width), -2, np.int32)  # -2 nothing, -1 floor, k face k
    floor = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
    fuv, _ = cam.project(floor)
    _poly(img, fuv, bgr(COLORS["floor"]))
    _poly(ids, fuv, -1, aa=False)
    px = cell_pixels(cam)
    segs = [[[x, 0, 0], [x, H, 0]] for x in range(1, W)] + [[[0, y, 0], [W, y, 0]] for y in range(1, H)]
    if segs and px >= GRID_MIN_PX:
        uv, _ = cam.project(np.array(segs, float).reshape(-1, 3))
        _polylines(img, uv.reshape(-1, 2, 2), bgr(COLORS["grid"]))
    if len(track.inflated):  # an inflated map's added cells: tiles on the floor
        corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
        tiles = np.column_stack([track.inflated, np.zeros(len(track.inflated))])[:, None, :] + corners[None]
        quads = np.rint(cam.project(tiles.reshape(-1, 3))[0] * 16).astype(np.int32).reshape(-1, 4, 2)
        for q in quads:
            cv2.fillConvexPoly(img, q, bgr(COLORS["inflated"]), cv2.LINE_8, 4)
    _polyline(img, fuv, bgr(COLORS["border"]), 2, closed=True)
    path = np.column_stack([track.expert_path + 0.5, np.full(len(track.expert_path), 0.005)])
    if len(path) > 1:
        uv, _ = cam.project(path)
        _polyline(img, uv, bgr(COLORS["expert"]), 2)
    for key, cell in (("start", world.start), ("goal", world.goal)):
        ring = _circle_pts(cell[0] + 0.5, cell[1] + 0.5, max(0.38, MARKER_MIN_PX / px))
        uv, _ = cam.project(np.column_stack([ring, np.full(len(ring), 0.004)]))
        _poly(img, uv, bgr(COLORS[key]))
        _polyline(img, uv, (40, 40, 40), 1, closed=True)
    far_rim, near_rim = _rim_faces(W, H, cam.eye)
    faces = far_rim + _face_list(track, cam.eye) + near_rim
    planes = np.zeros((max(len(faces), 1), 2))
    if faces:
        fixed = np.rint(cam.project(np.concatenate([f[2] for f in faces]))[0] * 16).astype(np.int32).reshape(-1, 4, 2)
        aa, l8 = cv2.LINE_AA, cv2.LINE_8
        edges = px >= EDGE_MIN_PX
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
            if edges:
                cv2.polylines(img, [q], True, edge, 1, aa, 4)
            cv2.fillConvexPoly(ids, q, k, l8, 4)
            planes[k] = (axis, corners[0, axis])
    # depth of each pixel: where its ray meets the plane of the face (or floor) it shows
    rays = _pixel_rays(cam)
    depth = np.empty(ids.shape, np.float32)
    surface_depth(ids, planes, rays, np.asarray(cam.eye, dtype=np.float64), depth)
    light_cam = cam.rotation @ LIGHT
    return Layer3D(cam, img, depth, rays, ids == -1, light_cam)


def static_topdown(track: Track, td: TopDown, width: int, height: int) -> np.ndarray:
    import cv2

    world = track.episode.world
    H, W = world.occupancy.shape
    img = solid(height, width, COLORS["background"])
    s = td.scale
    corners = td.project([[0, 0], [W, 0], [W, H], [0, H]])
    _poly(img, corners, bgr(COLORS["floor"]), aa=False)
    segs = [[[x, 0], [x, H]] for x in range(1, W)] + [[[0, y], [W, y]] for y in range(1, H)]
    if segs and s >= GRID_MIN_PX:
        _polylines(img, td.project(np.array(segs, float).reshape(-1, 2)).reshape(-1, 2, 2), bgr(COLORS["grid"]))
    if len(track.inflated):  # an inflated map's added cells, under the raw obstacles' colour
        c = td.project(track.inflated + np.array([0, 1]))
        quads = np.rint((c[:, None, :] + np.array([[0, 0], [s, 0], [s, s], [0, s]])) * 16).astype(np.int32)
        for q in quads:
            cv2.fillConvexPoly(img, q, bgr(COLORS["inflated"]), cv2.LINE_8, 4)
    if len(track.obstacles):  # one projection for all cells (a map has tens of thousands)
        c = td.project(track.obstacles + np.array([0, 1]))
        quads = np.rint((c[:, None, :] + np.array([[0, 0], [s, 0], [s, s], [0, s]])) * 16).astype(np.int32)
        fills = bgr(COLORS["obstacle"]), bgr(COLORS["wall"])
        for q, is_wall in zip(quads, track.is_wall):
            cv2.fillConvexPoly(img, q, fills[bool(is_wall)], cv2.LINE_8, 4)
    _polyline(img, corners, bgr(COLORS["border"]), 2, closed=True)
    if len(track.expert_path) > 1:
        _polyline(img, td.project(track.expert_path + 0.5), bgr(COLORS["expert"]), max(1, int(s / 10)))
    for key, cell in (("start", world.start), ("goal", world.goal)):
        c = td.project([[cell[0] + 0.5, cell[1] + 0.5]])[0]
        ring = _circle_pts(c[0], c[1], max(0.38 * s, MARKER_MIN_PX))
        _poly(img, ring, bgr(COLORS[key]))
        _polyline(img, ring, (40, 40, 40), 1, closed=True)
    return img


