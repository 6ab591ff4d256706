"""Real maps as occupancy grids: MovingAI benchmark maps (``.map``) and scenarios (``.scen``),
ROS ``map_server`` occupancy maps (a YAML file and its PGM or PNG image), plain images, and
the project's ASCII maps.

Every map comes out in gridnav's frame: ``occupancy[y, x]`` with y pointing north, so
``occupancy[::-1]`` is the file's row order (row 0 at the top); MovingAI and image (x, y)
coordinates are (column, row from the top), converted with ``y = height - 1 - row``.

Cells, by format:

- MovingAI ``.map``: ``.`` and ``G`` passable; ``@``, ``O``, ``T`` blocked; ``S`` (swamp) is
  passable and ``W`` (water) blocked, the choice of the benchmarks' octile scenarios, which
  never cross water (movingai.com/benchmarks/formats.html);
- ROS map_server (trinary mode; ``scale`` and ``raw`` read the same thresholds): pixel p has
  occupancy probability ``(255 - p) / 255`` (``p / 255`` with ``negate: 1``); occupied above
  ``occupied_thresh``, free below ``free_thresh``, unknown in between, which is blocked by
  default (``unknown_blocked=False`` makes it free);
- an image: dark is blocked (grey level below ``threshold`` x 255);
- ASCII: ``#`` blocked; ``.``, ``*``, ``S``, ``G`` free (as :meth:`gridnav.GridWorld.from_ascii`).

A bad file raises :class:`gridnav.errors.MapError` with one line naming the file and what is
wrong.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from .directions import rule_code
from .errors import MapError
from .expert import _DX, _DY, legal
from .world import GridWorld

MAX_SIDE = 8192
"""The longest side a map may have, in cells."""
MAX_CELLS = 2**26
"""The most cells a map may have (64 Mi: a 8192 x 8192 map)."""
PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")


@dataclass(frozen=True)
class GridMap:
    """An occupancy grid read from a file, in gridnav's frame."""

    occupancy: np.ndarray
    """(H, W) bool, True = blocked, ``[y, x]`` with y north."""
    source: str
    """``movingai``, ``ros``, ``image`` or ``ascii``."""
    path: Path
    resolution: float | None = None
    """Metres per cell (a ROS map's), else None."""
    origin: tuple[float, float, float] | None = None
    """The world pose of the lower-left cell's corner (x, y, yaw; a ROS map's), else None."""

    @property
    def height(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupancy.shape[1])


@dataclass(frozen=True)
class Scenario:
    """One problem of a MovingAI ``.scen`` file, in gridnav's frame."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    length: float
    """The file's optimal path length (cost 1 and sqrt(2), no corner cutting)."""


def _bad(path: Path, why: str) -> MapError:
    return MapError(f"map: {str(path)!r} {why}")


def _check_size(path: Path, h: int, w: int) -> None:
    if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE) or h * w > MAX_CELLS:
        raise _bad(path, f"is {w} x {h} cells; gridnav reads maps of 1 to {MAX_SIDE} cells a side, "
                         f"at most {MAX_CELLS} cells")


def _text(path: Path, limit: int = 2**28) -> str:
    try:
        if path.stat().st_size > limit:
            raise _bad(path, f"is larger than {limit} bytes")
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        if isinstance(exc, MapError):
            raise
        raise _bad(path, f"cannot be read ({type(exc).__name__})") from None


def load_map(path, threshold: float = 0.5, unknown_blocked: bool = True) -> GridMap:
    """The map in ``path``, by its suffix: ``.map`` (MovingAI), ``.yaml``/``.yml`` (ROS
    map_server, with its image), ``.png``/``.pgm`` (an image, dark = blocked below
    ``threshold``), anything else an ASCII map. MapError for a bad file."""
    p = Path(path)
    if not p.is_file():
        raise _bad(p, "is not a file")
    suffix = p.suffix.lower()
    if suffix == ".map":
        return _movingai(p)
    if suffix in (".yaml", ".yml"):
        return _ros(p, unknown_blocked)
    if suffix in (".png", ".pgm"):
        grey = _image(p)
        return GridMap(np.ascontiguousarray((grey < threshold * 255.0)[::-1]), "image", p)
    return _ascii(p)


def _movingai(p: Path) -> GridMap:
    lines = _text(p).splitlines()
    head: dict[str, str] = {}
    for i, line in enumerate(lines[:4]):
        key, _, value = line.strip().partition(" ")
        head[key] = value.strip()
        if key == "map":
            break
    if head.get("type") != "octile" or "map" not in head:
        raise _bad(p, "has not the MovingAI header (type octile, height H, width W, map)")
    try:
        h, w = int(head["height"]), int(head["width"])
    except (KeyError, ValueError):
        raise _bad(p, "has no integer height and width in its header") from None
    _check_size(p, h, w)
    rows = [ln.rstrip("\r\n") for ln in lines[i + 1:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != h:
        raise _bad(p, f"has {len(rows)} map rows, its header says {h} (truncated?)")
    occ = np.zeros((h, w), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != w:
            raise _bad(p, f"row {r + 1} has {len(row)} cells, the header says {w}")
        unknown = set(row) - PASSABLE - BLOCKED
        if unknown:
            raise _bad(p, f"row {r + 1} holds {sorted(unknown)[0]!r}; MovingAI cells are . G S @ O T W")
        occ[h - 1 - r] = [ch in BLOCKED for ch in row]
    return GridMap(occ, "movingai", p)


def _ros_fields(p: Path) -> dict[str, str]:
    """The flat ``key: value`` lines of a map_server YAML file (comments dropped)."""
    fields = {}
    for n, line in enumerate(_text(p, 2**20).splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise _bad(p, f"line {n} is not 'key: value'")
        fields[key.strip()] = value.strip().strip("'\"")
    return fields


def _number(p: Path, fields: dict, key: str, default=None, lo=-math.inf, hi=math.inf) -> float:
    if key not in fields:
        if default is None:
            raise _bad(p, f"has no {key!r}")
        return default
    try:
        v = float(fields[key])
    except ValueError:
        raise _bad(p, f"{key!r} is {fields[key]!r}, not a number") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise _bad(p, f"{key!r} is {fields[key]}, outside [{lo:g}, {hi:g}]")
    return v


def _ros(p: Path, unknown_blocked: bool) -> GridMap:
    f = _ros_fields(p)
    if "image" not in f:
        raise _bad(p, "has no 'image'")
    resolution = _number(p, f, "resolution", lo=1e-9)
    occupied = _number(p, f, "occupied_thresh", 0.65, 0.0, 1.0)
    free = _number(p, f, "free_thresh", 0.196, 0.0, 1.0)
    negate = _number(p, f, "negate", 0.0, 0.0, 1.0)
    if negate not in (0.0, 1.0) or free > occupied:
        raise _bad(p, "needs negate 0 or 1 and free_thresh <= occupied_thresh")
    mode = f.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise _bad(p, f"mode is {mode!r}, not trinary, scale or raw")
    try:
        origin = tuple(float(v) for v in f.get("origin", "[0, 0, 0]").strip("[]").split(","))
    except ValueError:
        origin = ()
    if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
        raise _bad(p, "'origin' is not [x, y, yaw]")
    image = (p.parent / f["image"]) if not Path(f["image"]).is_absolute() else Path(f["image"])
    if not image.is_file():
        raise _bad(p, f"names the image {f['image']!r}, which is not there")
    grey = _image(image)
    prob = grey / 255.0 if negate else (255.0 - grey) / 255.0
    blocked = prob > occupied
    unknown = ~blocked & ~(prob < free)
    occ = blocked | (unknown if unknown_blocked else False)
    return GridMap(np.ascontiguousarray(occ[::-1]), "ros", p, resolution, origin)  # type: ignore[arg-type]


def _image(p: Path) -> np.ndarray:
    """(rows, columns) float64 grey levels 0..255 of a PNG or PGM image, row 0 at the top."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(p) as img:
            w, h = img.size
            _check_size(p, h, w)
            grey = np.asarray(img.convert("L"), dtype=np.float64)
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as exc:
        if isinstance(exc, MapError):
            raise
        raise _bad(p, f"is not a readable PNG or PGM image ({type(exc).__name__})") from None
    return grey


def _ascii(p: Path) -> GridMap:
    lines = [ln.strip() for ln in _text(p, 2**26).splitlines() if ln.strip()]
    if not lines:
        raise _bad(p, "is empty")
    _check_size(p, len(lines), len(lines[0]))
    occ = np.zeros((len(lines), len(lines[0])), dtype=bool)
    for r, line in enumerate(lines):
        if len(line) != occ.shape[1]:
            raise _bad(p, f"row {r + 1} has {len(line)} cells, expected {occ.shape[1]} (ragged rows)")
        unknown = set(line) - set("#.*SG")
        if unknown:
            raise _bad(p, f"row {r + 1} holds {sorted(unknown)[0]!r}; ASCII maps use # . * S G")
        occ[len(lines) - 1 - r] = [ch == "#" for ch in line]
    return GridMap(occ, "ascii", p)


def occupancy_sha256(occupancy) -> str:
    """The hex SHA-256 of an occupancy grid: its ``H x W`` cells as bytes (1 blocked, 0 free),
    ``[y, x]`` in gridnav's frame, row y = 0 (south) first. Two maps with the same digest and
    shape are the same world, whatever file they came from."""
    return hashlib.sha256(np.ascontiguousarray(occupancy, dtype=np.bool_).view(np.uint8).tobytes()).hexdigest()


@njit(cache=True)
def _components(occ, rule, labels, stack):
    """Label every free cell (``labels[y*w + x]``) with its connected component under move rule
    ``rule`` (-1 at blocked cells): a cell reaches another iff they share a label, the moves of
    both rules being symmetric. Returns the number of components."""
    h, w = occ.shape
    for c in range(h * w):
        labels[c] = -1
    n = 0
    for c0 in range(h * w):
        if labels[c0] >= 0 or occ[c0 // w, c0 % w]:
            continue
        labels[c0] = n
        stack[0] = c0
        top = 1
        while top > 0:
            top -= 1
            u = stack[top]
            ux = u % w
            uy = u // w
            for i in range(8):
                if legal(occ, ux, uy, i, rule):
                    v = (uy + _DY[i]) * w + ux + _DX[i]
                    if labels[v] < 0:
                        labels[v] = n
                        stack[top] = v
                        top += 1
        n += 1
    return n


def default_distance(gmap: GridMap) -> float:
    """The least start-goal distance on ``gmap`` when none is given: a quarter of its shorter side, in cells."""
    return min(gmap.width, gmap.height) / 4


class MapSampler:
    """Start and goal pairs drawn on one map under one diagonal rule: the one drawer of
    gridnav's map worlds (:func:`draw_world`, map datasets, DAgger on a map). Built once per map
    (its free cells and their connected components); each :meth:`draw` costs the free cells
    of one component. MapError when no two free cells are connected under the rule."""

    def __init__(self, gmap: GridMap, diagonal: str = "free"):
        occ = np.ascontiguousarray(gmap.occupancy, dtype=np.bool_)
        self.gmap, self.diagonal = gmap, diagonal
        rule = rule_code(diagonal)
        ys, xs = np.nonzero(~occ)
        if not len(xs):
            raise _bad(gmap.path, "has no free cell")
        labels = np.empty(occ.size, dtype=np.int64)
        _components(occ, rule, labels, np.empty(occ.size, dtype=np.int64))
        lab = labels[ys * occ.shape[1] + xs]
        if np.bincount(lab).max() < 2:
            raise _bad(gmap.path, f"has no start and goal: no two free cells are connected under diagonal rule "
                                  f"{diagonal!r}")
        self._xs, self._ys, self._lab = xs, ys, lab
        self._order = np.argsort(lab, kind="stable")  # each component's cells, in free-cell order
        self._first = np.searchsorted(lab[self._order], np.arange(lab.max() + 2))

    def default_distance(self) -> float:
        """:func:`default_distance` of the map."""
        return default_distance(self.gmap)

    def draw(self, rng: np.random.Generator, min_distance: float | None = None,
             max_attempts: int = 100) -> tuple[tuple[int, int], tuple[int, int]]:
        """(start, goal): a goal drawn uniformly among the free cells, then a start among the
        other free cells that reach it under the rule and lie at least ``min_distance`` (default
        :meth:`default_distance`) from it, by ``rng``; a new goal when there is none, up to
        ``max_attempts`` goals (MapError after that)."""
        xs, ys = self._xs, self._ys
        least = self.default_distance() if min_distance is None else float(min_distance)
        for _ in range(max_attempts):
            k = int(rng.integers(len(xs)))
            gx, gy = int(xs[k]), int(ys[k])
            members = self._order[self._first[self._lab[k]]:self._first[self._lab[k] + 1]]
            d2 = (xs[members] - gx) ** 2 + (ys[members] - gy) ** 2
            ok = members[(d2 >= least * least) & (d2 > 0)]
            if len(ok):
                j = ok[int(rng.integers(len(ok)))]
                return (int(xs[j]), int(ys[j])), (gx, gy)
        raise _bad(self.gmap.path, f"gave no start and goal {least:g} cells apart and connected in {max_attempts} draws")


def draw_world(gmap: GridMap, rng: np.random.Generator, diagonal: str = "free", min_distance: float | None = None,
               max_attempts: int = 100) -> GridWorld:
    """A world on ``gmap``: start and goal drawn by :meth:`MapSampler.draw` (a goal uniformly
    among its free cells, then a start among the free cells that reach it under ``diagonal``
    and lie at least ``min_distance``, default a quarter of the shorter side, from it; a new
    goal when there is none, up to ``max_attempts`` goals, MapError after that)."""
    start, goal = MapSampler(gmap, diagonal).draw(rng, min_distance, max_attempts)
    return GridWorld(gmap.occupancy, start, goal)


def load_scenarios(path) -> list[Scenario]:
    """The problems of a MovingAI ``.scen`` file (``version 1``), start and goal in gridnav's
    frame. MapError for a bad file."""
    p = Path(path)
    lines = [ln for ln in _text(p).splitlines() if ln.strip()]
    if not lines or lines[0].split()[:1] != ["version"] or lines[0].split()[1:2] not in (["1"], ["1.0"]):
        raise _bad(p, "does not start with 'version 1' (a MovingAI scenario file)")
    out = []
    for n, line in enumerate(lines[1:], 2):
        cells = line.split("\t") if "\t" in line else line.split()
        if len(cells) != 9:
            raise _bad(p, f"line {n} has {len(cells)} fields, a scenario has 9")
        try:
            bucket, w, h, sx, sy, gx, gy = (int(cells[i]) for i in (0, 2, 3, 4, 5, 6, 7))
            length = float(cells[8])
        except ValueError:
            raise _bad(p, f"line {n} has a field that is not a number") from None
        _check_size(p, h, w)
        if not all(0 <= x < w for x in (sx, gx)) or not all(0 <= y < h for y in (sy, gy)) \
                or not (math.isfinite(length) and length >= 0):
            raise _bad(p, f"line {n}: a start or goal outside its {w} x {h} map, or a bad length")
        out.append(Scenario(bucket, cells[1], w, h, (sx, h - 1 - sy), (gx, h - 1 - gy), length))
    return out
