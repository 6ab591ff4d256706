"""A small top-down raster of a grid episode, drawn with numpy only (the core's renderer; the
richer frames and Rerun logging live in the viz package)."""

from __future__ import annotations

import numpy as np

FREE = (245, 245, 240)
BLOCKED = (60, 60, 70)
START = (200, 200, 255)
GOAL = (40, 170, 60)
AGENT = (220, 60, 40)


def top_down(occupancy: np.ndarray, start, goal, cell, cell_px: int = 12, position=None,
             radius: float = 0.38) -> np.ndarray:
    """uint8 (H, W, 3) frame, north at the top: ``cell_px`` pixels per cell, blocked cells dark,
    the start pale blue, the goal green and the agent a red disc of ``radius`` (world units) on
    its cell, or centred on ``position`` (x, y in world units, e.g. a physics agent's centre)."""
    h, w = occupancy.shape
    grid = np.empty((h, w, 3), dtype=np.uint8)
    grid[:] = FREE
    grid[occupancy] = BLOCKED
    grid[start[1], start[0]] = START
    grid[goal[1], goal[0]] = GOAL
    img = np.repeat(np.repeat(grid[::-1], cell_px, axis=0), cell_px, axis=1)
    if position is None:
        position = (int(cell[0]) + 0.5, int(cell[1]) + 0.5)
    px, py = float(position[0]), float(position[1])
    rows = np.arange(img.shape[0])
    cols = np.arange(img.shape[1])
    ys = h - (rows + 0.5) / cell_px  # world y of each pixel row's centre
    xs = (cols + 0.5) / cell_px
    near_r = np.flatnonzero(np.abs(ys - py) <= radius)
    near_c = np.flatnonzero(np.abs(xs - px) <= radius)
    if len(near_r) and len(near_c):
        disc = (ys[near_r, None] - py) ** 2 + (xs[None, near_c] - px) ** 2 <= radius ** 2
        img[np.ix_(near_r, near_c)] = np.where(disc[..., None], np.array(AGENT, np.uint8), img[np.ix_(near_r, near_c)])
    # thin grid lines
    img[::cell_px, :] = (img[::cell_px, :] * 0.85).astype(np.uint8)
    img[:, ::cell_px] = (img[:, ::cell_px] * 0.85).astype(np.uint8)
    return img
