"""A small top-down raster of a grid episode, drawn with numpy only (the core's renderer; the
richer frames and Rerun logging live in the viz package)."""

from __future__ import annotations

import numpy as np

FREE = (245, 245, 240)
BLOCKED = (60, 60, 70)
START = (200, 200, 255)
GOAL = (40, 170, 60)
AGENT = (220, 60, 40)


def top_down(occupancy: np.ndarray, start, goal, cell, cell_px: int = 12) -> np.ndarray:
    """uint8 (H, W, 3) frame, north at the top: ``cell_px`` pixels per cell, blocked cells dark,
    the start pale blue, the goal green and the agent a red disc on its cell."""
    h, w = occupancy.shape
    grid = np.empty((h, w, 3), dtype=np.uint8)
    grid[:] = FREE
    grid[occupancy] = BLOCKED
    grid[start[1], start[0]] = START
    grid[goal[1], goal[0]] = GOAL
    img = np.repeat(np.repeat(grid[::-1], cell_px, axis=0), cell_px, axis=1)
    r = np.arange(cell_px) + 0.5 - cell_px / 2
    disc = (r[:, None] ** 2 + r[None, :] ** 2) <= (0.38 * cell_px) ** 2
    row = (h - 1 - int(cell[1])) * cell_px
    col = int(cell[0]) * cell_px
    img[row:row + cell_px, col:col + cell_px][disc] = AGENT
    # thin grid lines
    img[::cell_px, :] = (img[::cell_px, :] * 0.85).astype(np.uint8)
    img[:, ::cell_px] = (img[:, ::cell_px] * 0.85).astype(np.uint8)
    return img
