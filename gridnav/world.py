"""Grid worlds and their generator.

A world is a square occupancy grid indexed ``occupancy[y, x]`` (True = blocked), with a start
and a goal cell. Cell (x, y) covers [x, x+1) x [y, y+1) in world units; x east, y north.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from ._rng import fill_random
from .directions import DIAGONAL_RULES, rule_code
from .errors import ConfigError, MapError, WorldGenerationError
from .expert import Workspace, search_kernel
from .validate import MAX_ATTEMPTS, MAX_SIZE, check_cell, check_choice, check_grid, check_int, check_number

PAIR_CANDIDATES = 16
"""Start/goal candidate pairs drawn per attempt (rejection sampling on one world)."""

def max_walls(size: int, wall_max_len: int) -> int:
    """The most walls a world may ask for: 4 x size^2 / wall_max_len, enough to cover the grid
    four times over (it bounds the uniforms one attempt draws, and its work, by ~5 x size^2)."""
    return 4 * size * size // max(wall_max_len, 1)


@dataclass(frozen=True)
class WorldConfig:
    """How random worlds are drawn. Validated on construction (ConfigError names the field)."""

    size: int = 20
    """Side of the square grid, in cells (>= 2)."""
    obstacle_prob: float = 0.1
    """Probability that each cell holds a single-cell obstacle, in [0, 1]."""
    wall_count: int = 0
    """Straight walls (horizontal or vertical) added after the obstacles."""
    wall_min_len: int = 3
    """Shortest wall, in cells."""
    wall_max_len: int = 10
    """Longest wall, in cells (<= size when walls are drawn)."""
    min_start_goal_distance: float = 8.0
    """Least Euclidean distance between start and goal cell centres, in cells."""
    diagonal: str = "free"
    """Diagonal rule under which start and goal must be connected: free or no-corner-cut."""
    max_attempts: int = 100
    """Worlds drawn before giving up with WorldGenerationError."""

    def __post_init__(self):
        check_int("size", self.size, 2, MAX_SIZE)
        check_number("obstacle_prob", self.obstacle_prob, 0.0, 1.0)
        check_int("wall_count", self.wall_count, 0)
        check_int("wall_min_len", self.wall_min_len, 1)
        check_int("wall_max_len", self.wall_max_len, 1)
        if self.wall_max_len < self.wall_min_len:
            raise ConfigError("wall_max_len", self.wall_max_len, f">= wall_min_len ({self.wall_min_len})")
        if self.wall_count > 0 and self.wall_max_len > self.size:
            raise ConfigError("wall_max_len", self.wall_max_len, f"<= size ({self.size}) so walls fit inside the grid")
        if self.wall_count > max_walls(self.size, self.wall_max_len):
            raise ConfigError("wall_count", self.wall_count, f"an integer in [0, {max_walls(self.size, self.wall_max_len)}]"
                              " (4 x size^2 / wall_max_len: enough walls to cover the grid four times)")
        far = (self.size - 1) * math.sqrt(2.0)
        check_number("min_start_goal_distance", self.min_start_goal_distance, 0.0, far)
        check_choice("diagonal", self.diagonal, DIAGONAL_RULES)
        check_int("max_attempts", self.max_attempts, 1, MAX_ATTEMPTS)

    @property
    def block_size(self) -> int:
        """Uniform draws one generation attempt consumes."""
        return self.size * self.size + 4 * self.wall_count + 4 * PAIR_CANDIDATES

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "WorldConfig":
        return cls(**d)


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A grid (``occupancy[y, x]``, True = blocked) with a start and a goal (x, y) cell."""

    occupancy: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]

    def __post_init__(self):
        occ = check_grid("occupancy", self.occupancy)
        object.__setattr__(self, "occupancy", occ)
        object.__setattr__(self, "start", check_cell("start", self.start, occ))
        object.__setattr__(self, "goal", check_cell("goal", self.goal, occ))

    @property
    def size(self) -> int:
        return int(self.occupancy.shape[1])

    def __eq__(self, other):
        if not isinstance(other, GridWorld):
            return NotImplemented
        return (
            self.start == other.start
            and self.goal == other.goal
            and np.array_equal(self.occupancy, other.occupancy)
        )

    def render(self, path=None) -> str:
        """ASCII picture, north at the top: ``#`` blocked, ``.`` free, ``S`` start, ``G`` goal,
        ``*`` the cells of ``path`` (a sequence of (x, y))."""
        h, w = self.occupancy.shape
        rows = [["#" if self.occupancy[y, x] else "." for x in range(w)] for y in range(h)]
        for x, y in path or ():
            rows[y][x] = "*"
        rows[self.start[1]][self.start[0]] = "S"
        rows[self.goal[1]][self.goal[0]] = "G"
        return "\n".join("".join(r) for r in reversed(rows))

    def __str__(self) -> str:
        return self.render()

    @classmethod
    def from_ascii(cls, text: str) -> "GridWorld":
        """Parse a map drawn as :meth:`render` draws it (north up; ``*`` counts as free)."""
        lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
        if not lines:
            raise MapError("map: empty")
        width = len(lines[0])
        occ = np.zeros((len(lines), width), dtype=bool)
        found: dict[str, list] = {"S": [], "G": []}
        for r, line in enumerate(lines):
            if len(line) != width:
                raise MapError(f"map: row {r + 1} has {len(line)} cells, expected {width} (ragged rows)")
            y = len(lines) - 1 - r
            for x, ch in enumerate(line):
                if ch == "#":
                    occ[y, x] = True
                elif ch in "SG":
                    found[ch].append((x, y))
                elif ch not in ".*":
                    raise MapError(f"map: unknown character {ch!r} at row {r + 1}, column {x + 1}; allowed: # . S G *")
        for ch, name in (("S", "start"), ("G", "goal")):
            if len(found[ch]) != 1:
                raise MapError(f"map: expected exactly one {ch} ({name}), found {len(found[ch])}")
        return cls(occ, found["S"][0], found["G"][0])


@njit(cache=True, inline="always")
def layout(u, size, prob, walls, wmin, wmax, occ) -> int:
    """The obstacles and walls of one generation attempt from the uniforms ``u`` (layout: size*size
    obstacle draws, 4 per wall, 4 per start/goal candidate) into ``occ``; returns the index in
    ``u`` of the first candidate's draws."""
    k = 0
    for y in range(size):
        for x in range(size):
            occ[y, x] = u[k] < prob
            k += 1
    for _ in range(walls):
        horizontal = u[k] < 0.5
        length = wmin + int(u[k + 1] * (wmax - wmin + 1))
        along = int(u[k + 2] * (size - length + 1))
        across = int(u[k + 3] * size)
        k += 4
        for j in range(length):
            if horizontal:
                occ[across, along + j] = True
            else:
                occ[along + j, across] = True
    return k


@njit(cache=True, inline="always")
def candidate(u, k, size, occ, min_dist, out) -> bool:
    """The start/goal candidate drawn at ``u[k:k+4]`` into ``out = [sx, sy, gx, gy]``: True when
    both cells are free, distinct and at least ``min_dist`` apart (connectivity is the caller's
    test)."""
    sx = int(u[k] * size)
    sy = int(u[k + 1] * size)
    gx = int(u[k + 2] * size)
    gy = int(u[k + 3] * size)
    if occ[sy, sx] or occ[gy, gx] or (sx == gx and sy == gy):
        return False
    if (sx - gx) ** 2 + (sy - gy) ** 2 < min_dist * min_dist - 1e-9:  # exact at (size-1)*sqrt(2)
        return False
    out[0] = sx
    out[1] = sy
    out[2] = gx
    out[3] = gy
    return True


@njit(cache=True)
def build_world(u, size, prob, walls, wmin, wmax, min_dist, rule, complete, occ, out,
                g, parent, closed, kf, kg, ks, knode):
    """One generation attempt from the uniforms ``u`` (:func:`layout`). Fills ``occ`` and ``out =
    [sx, sy, gx, gy]`` with the first :func:`candidate` pair that is connected under ``rule``;
    the expert's search for that pair is left in the workspace arrays (see ``search_kernel``).

    Returns 0 on success, 1 when no candidate pair is free and far enough apart, 2 when such
    pairs exist but none is connected (``out`` then holds the last one tried).
    """
    k = layout(u, size, prob, walls, wmin, wmax, occ)
    status = 1
    for _ in range(PAIR_CANDIDATES):
        ok = candidate(u, k, size, occ, min_dist, out)
        k += 4
        if not ok:
            continue
        cost = search_kernel(occ, out[0], out[1], out[2], out[3], rule, complete, g, parent, closed, kf, kg, ks, knode)
        if cost < np.inf:
            return 0
        status = 2
    return status


@njit(cache=True)
def build_from_stream(st, block, max_attempts, size, prob, walls, wmin, wmax, min_dist, rule, complete, occ, out,
                      g, parent, closed, kf, kg, ks, knode, fail) -> bool:
    """:func:`build_world` on successive blocks of the random stream ``st`` (``gridnav._rng``)
    until one succeeds, at most ``max_attempts`` times: True, or False with ``fail[1], fail[2]``
    the attempts that failed the distance / connectivity constraint (the attempts of
    :func:`generate_world`, in compiled code: the datasets' runs, the envs' world batches)."""
    far = 0
    link = 0
    for _ in range(max_attempts):
        fill_random(st, block)
        status = build_world(block, size, prob, walls, wmin, wmax, min_dist, rule, complete, occ, out,
                             g, parent, closed, kf, kg, ks, knode)
        if status == 0:
            return True
        if status == 1:
            far += 1
        else:
            link += 1
    fail[1] = far
    fail[2] = link
    return False


def kernel_args(config: WorldConfig) -> tuple:
    """The scalar arguments of :func:`build_world` for ``config``."""
    return (
        config.size,
        float(config.obstacle_prob),
        config.wall_count,
        config.wall_min_len,
        config.wall_max_len,
        float(config.min_start_goal_distance),
        rule_code(config.diagonal),
    )


def failure_message(config: WorldConfig, far_failures: int, link_failures: int) -> str:
    """The WorldGenerationError text after every attempt failed."""
    if far_failures >= link_failures:
        what = (
            f"no free start and goal cells at distance >= {config.min_start_goal_distance:g} "
            f"(obstacle_prob={config.obstacle_prob:g}, wall_count={config.wall_count})"
        )
    else:
        what = f"no start and goal connected under diagonal rule {config.diagonal!r}"
    return f"{what} in {config.max_attempts} attempts"


def generate_world(config: WorldConfig, rng: np.random.Generator) -> GridWorld:
    """Draw a random world: obstacles, then walls, then a connected start/goal pair.

    Each attempt consumes ``config.block_size`` uniforms from ``rng``; after
    ``config.max_attempts`` failed attempts, raises :class:`WorldGenerationError` naming the
    constraint that failed.
    """
    if not isinstance(config, WorldConfig):
        raise ConfigError("config", type(config).__name__, "a WorldConfig")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", type(rng).__name__, "a numpy.random.Generator (np.random.default_rng(seed))")
    size = config.size
    occ = np.empty((size, size), dtype=np.bool_)
    ws = Workspace(size * size)
    out = np.empty(4, dtype=np.int64)
    block = np.empty(config.block_size)
    args = kernel_args(config)
    failures = [0, 0, 0]
    for _ in range(config.max_attempts):
        rng.random(out=block)
        status = build_world(block, *args, False, occ, out, *ws.arrays())
        if status == 0:
            return GridWorld(occ.copy(), (int(out[0]), int(out[1])), (int(out[2]), int(out[3])))
        failures[status] += 1
    raise WorldGenerationError(failure_message(config, failures[1], failures[2]))
