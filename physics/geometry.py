"""The static geometry of a physics world: blocked cells as boxes, the world's edges, filters.

World units are cells; x east, y north; cell (x, y) is [x, x+1) x [y, y+1). Every blocked
cell lies on ``space.static_body``: each vertical stack of identical horizontal runs of blocked
cells is one axis-aligned box (:func:`merged_rectangles`). The union of the boxes is exactly the
union of the blocked cells, so every query sees the same geometry as one box per cell, with
fewer shapes. Four segments on the static body close the world's edges.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import lib
from numba import njit

OBSTACLE_CATEGORY = 0b01
"""Collision category of the static shapes (obstacles and boundary)."""
AGENT_CATEGORY = 0b10
"""Collision category of the agent's circle."""
_ALL = pymunk.ShapeFilter.ALL_MASKS()
SENSOR_FILTER = pymunk.ShapeFilter(mask=_ALL ^ AGENT_CATEGORY)
"""Query filter of the sensors: everything but the agent."""
AGENT_FILTER = pymunk.ShapeFilter(categories=AGENT_CATEGORY, mask=_ALL ^ AGENT_CATEGORY)
"""The agent shape's own filter."""
OBSTACLE_FILTER = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
AGENT_TYPE = 1
"""``collision_type`` of the agent's circle: the contact callbacks handle (AGENT_TYPE, any), and
only static shapes can touch the agent."""
STATIC_FRICTION = 1.0
"""Friction coefficient of the static shapes (pymunk multiplies it by the agent's)."""
STATIC_ELASTICITY = 1.0
"""Elasticity of the static shapes (pymunk multiplies it by the agent's)."""

_INF = math.inf


def merged_rectangles(occupancy) -> list[tuple[int, int, int, int]]:
    """Blocked cells of ``occupancy[y, x]`` as disjoint boxes (x0, y0, x1, y1), world units.

    Each row's maximal runs of blocked cells are stacked upward while the run above has the same
    x extent; the boxes cover exactly the blocked cells. Sorted by (y0, x0).
    """
    rows = np.asarray(occupancy, dtype=bool).tolist()
    done: list[list[int]] = []
    open_: dict[tuple[int, int], list[int]] = {}
    for y, row in enumerate(rows):
        nxt = {}
        x, w = 0, len(row)
        while x < w:
            if not row[x]:
                x += 1
                continue
            x0 = x
            while x < w and row[x]:
                x += 1
            box = open_.pop((x0, x), None)
            if box is None:
                box = [x0, y, x, y + 1]
            else:
                box[3] = y + 1
            nxt[(x0, x)] = box
        done.extend(open_.values())
        open_ = nxt
    done.extend(open_.values())
    return sorted((tuple(b) for b in done), key=lambda b: (b[1], b[0]))  # type: ignore[misc]


def _static(shapes):
    """The static shapes' filter, friction and elasticity, through the chipmunk setters pymunk's
    properties call (its attribute checks were a third of building a world's boxes)."""
    for shape in shapes:
        cp = shape._shape
        lib.cpShapeSetFilter(cp, OBSTACLE_FILTER)
        lib.cpShapeSetFriction(cp, STATIC_FRICTION)
        lib.cpShapeSetElasticity(cp, STATIC_ELASTICITY)
    return shapes


def box_shapes(body: pymunk.Body, rectangles) -> tuple[pymunk.Poly, ...]:
    """One box on ``body`` per rectangle (x0, y0, x1, y1) (:func:`merged_rectangles`), with the
    static shapes' filter, friction and elasticity."""
    return _static(tuple(pymunk.Poly.create_box_bb(body, pymunk.BB(*r)) for r in rectangles))


def reshape_box(shape: pymunk.Poly, rectangle) -> None:
    """Make a box of :func:`box_shapes` (out of any space) the box of another rectangle: the
    vertices ``pymunk.Poly.create_box_bb`` gives (east-south, east-north, west-north,
    west-south), so the shape is the one :func:`box_shapes` would build (tested)."""
    x0, y0, x1, y1 = rectangle
    shape.unsafe_set_vertices([(x1, y0), (x1, y1), (x0, y1), (x0, y0)])


def edge_shapes(body: pymunk.Body, width: int, height: int) -> tuple[pymunk.Segment, ...]:
    """The four segments closing a ``width`` x ``height`` world (south, east, north, west) on
    ``body``, with the static shapes' filter, friction and elasticity."""
    w, h = width, height
    edges = (((0, 0), (w, 0)), ((w, 0), (w, h)), ((w, h), (0, h)), ((0, h), (0, 0)))
    return _static(tuple(pymunk.Segment(body, a, b, 0.0) for a, b in edges))


def edge_regions(width: int, height: int) -> tuple[tuple[float, float, float, float], ...]:
    """The region beyond each edge segment of :func:`edge_shapes` (x0, y0, x1, y1; infinite
    sides)."""
    return ((-_INF, -_INF, _INF, 0.0), (float(width), -_INF, _INF, _INF),
            (-_INF, float(height), _INF, _INF), (-_INF, -_INF, 0.0, _INF))


def add_static_geometry(space: pymunk.Space, occupancy: np.ndarray):
    """Add the boxes of the blocked cells and the four edge segments (south, east, north, west)
    to ``space.static_body``. Returns (rectangles, obstacles, boundary, box): ``box`` maps each
    shape to its (x0, y0, x1, y1), an edge segment to the region beyond it (infinite sides)."""
    h, w = occupancy.shape
    static = space.static_body
    rectangles = merged_rectangles(occupancy)
    obstacles = box_shapes(static, rectangles)
    boundary = edge_shapes(static, w, h)
    box: dict[pymunk.Shape, tuple[float, float, float, float]] = {}
    for shape, r in zip(obstacles, rectangles):
        box[shape] = tuple(float(v) for v in r)  # type: ignore[assignment]
    for shape, r in zip(boundary, edge_regions(w, h)):
        box[shape] = r
    space.add(*obstacles, *boundary)
    return rectangles, obstacles, boundary, box


@njit(cache=True)
def _boxes_kernel(occ, out):
    h, w = occ.shape
    open_x1 = np.full(w, -1, dtype=np.int64)
    open_id = np.zeros(w, dtype=np.int64)
    n = 0
    for y in range(h):
        next_x1 = np.full(w, -1, dtype=np.int64)
        next_id = np.zeros(w, dtype=np.int64)
        x = 0
        while x < w:
            if not occ[y, x]:
                x += 1
                continue
            x0 = x
            while x < w and occ[y, x]:
                x += 1
            if open_x1[x0] == x:  # the run below has the same extent: stack onto its box
                b = open_id[x0]
                out[b, 3] = y + 1
            else:
                b = n
                out[b, 0], out[b, 1], out[b, 2], out[b, 3] = x0, y, x, y + 1
                n += 1
            next_x1[x0] = x
            next_id[x0] = b
        open_x1, open_id = next_x1, next_id
    return n


def merged_boxes(occupancy) -> np.ndarray:
    """:func:`merged_rectangles` as an (R, 4) int64 array, in compiled code (the same boxes in
    the same order, tested): a box is created at its lowest row, rows in order and runs west to
    east, which is the (y0, x0) order."""
    occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    out = np.empty((occ.size, 4), dtype=np.int64)
    return out[:_boxes_kernel(occ, out)]
