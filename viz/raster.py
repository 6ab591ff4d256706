"""The numba raster kernels the per-frame layers are drawn with: anti-aliased lines, discs and
a shaded sphere, all depth tested against a depth buffer; a contact shadow on the floor; and the
depth map of the static 3D scene.

Images are (H, W, 3) uint8 BGR, colours BGR floats 0..255, depth buffers (H, W) float32 holding
the camera z of the nearest surface (the top-down view uses a flat buffer of +3e38 and depth 1).
A pixel is drawn where its depth is not behind ``zb * (1 + bias)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

@njit(cache=True)
def blend(img, zb, x, y, z, b, g, r, a, write_depth):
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
def line(img, zb, x0, y0, z0, x1, y1, z1, b, g, r, hw, bias):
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
            blend(img, zb, x, y, z, b, g, r, a, False)


@njit(cache=True)
def disc(img, zb, cx, cy, z, rad, b, g, r, bias):
    """A flat anti-aliased disc of radius ``rad`` px at depth z (depth tested)."""
    h, w = zb.shape
    for y in range(max(0, int(cy - rad - 1)), min(h - 1, int(cy + rad + 1)) + 1):
        for x in range(max(0, int(cx - rad - 1)), min(w - 1, int(cx + rad + 1)) + 1):
            d = math.sqrt((x - cx) ** 2 + (y - cy) ** 2)
            a = rad + 0.5 - d
            if a <= 0.0 or z > zb[y, x] * (1.0 + bias):
                continue
            blend(img, zb, x, y, z, b, g, r, min(a, 1.0), False)


@njit(cache=True)
def sphere(img, zb, cx, cy, zc, rad_px, rad_w, b, g, r, lx, ly, lz, amb, dif):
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
            blend(img, zb, x, y, z, cb, cg, cr, min(a, 1.0) * (0.4 if ghost else 1.0), False)


@njit(cache=True)
def shadow(img, rays, eye, visible_floor, px, py, rad, strength, cx, cy, rpx):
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



@njit(cache=True)
def lines(img, zb, seg, col, hw, bias):
    """Draw segments ``seg[k] = (u0, v0, z0, u1, v1, z1)`` with colours ``col[k]`` (BGR) and
    half-widths ``hw[k]``."""
    for k in range(seg.shape[0]):
        line(img, zb, seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3], seg[k, 4], seg[k, 5],
              col[k, 0], col[k, 1], col[k, 2], hw[k], bias)


@njit(cache=True)
def discs(img, zb, pts, col, rad, bias):
    """Draw discs at ``pts[k] = (u, v, z)`` with colours ``col[k]`` and radii ``rad[k]`` px."""
    for k in range(pts.shape[0]):
        disc(img, zb, pts[k, 0], pts[k, 1], pts[k, 2], rad[k], col[k, 0], col[k, 1], col[k, 2], bias)



@njit(cache=True)
def surface_depth(ids, planes, rays, eye, out):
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

