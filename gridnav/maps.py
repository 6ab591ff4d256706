"""Real maps as occupancy grids: MovingAI benchmark maps (``.map``) and scenarios (``.scen``),
ROS ``map_server`` occupancy maps (a YAML file and its PGM or PNG image), plain images, and
the project's ASCII maps.

Every map comes out in gridnav's frame: ``occupancy[y, x]`` with y pointing north, so
``occupancy[::-1]`` is the file's row order (row 0 at the top); MovingAI and image (x, y)
coordinates are (column, row from the top), converted with ``y = height - 1 - row``.

Cells, by format:

- MovingAI ``.map``: ``.`` and ``G`` passable; ``@``, ``O``, ``T`` blocked; ``S`` (swamp) is
  passable and ``W`` (water) blocked, the choice of the benchmarks' octile scenarios, which
  never cross water (movingai.com/benchmarks/formats.html). The map is the ``height`` rows
  after the ``map`` line; text after them (the citation block some copies carry) is ignored,
  and said in :attr:`GridMap.notes`;
- ROS map_server: each pixel's occupancy as map_server's mode (``trinary``, ``scale`` or
  ``raw``) gives it, blocked where occupied and, by default, where unknown
  (``unknown_blocked=False`` makes unknown cells free): :mod:`gridnav.mapimages`;
- an image (PGM of any maxval, 8- or 16-bit PNG): dark is blocked (grey level below
  ``threshold`` x the image's maxval);
- ASCII: ``#`` blocked; ``.``, ``*``, ``S``, ``G`` free (as :meth:`gridnav.GridWorld.from_ascii`).

Files are read through :mod:`gridnav.reading` (regular files only, a byte cap per format). A bad
file raises :class:`gridnav.errors.MapError` with one line naming the file and what is wrong; a
bad argument :class:`gridnav.errors.ConfigError`.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import numpy as np

from .directions import rule_code
from .errors import ConfigError, MapError
from .mapcells import component_order, components, far_cell, free_cells
from .mapimages import MAX_CELLS, MAX_SIDE, bad as _bad, check_size as _check_size, image_path, \
    occupancy_values, read_pixels, ros_fields
from .reading import check_regular, read_text, regular_problem
from .validate import MAX_ATTEMPTS, check_bool, check_cell_inside, check_grid, check_int, check_number
from .world import GridWorld

MAP_MAX_BYTES = 2**27
"""The largest MovingAI or ASCII map file read (128 MiB: a 8192 x 8192 map and its line ends)."""
SCEN_MAX_BYTES = 2**27
"""The largest scenario file read."""
SCEN_MAX_LINES = 2**20
"""The most lines a scenario file may have."""
MIN_LENGTH_TOLERANCE = 1e-4
"""The least tolerance of a scenario's reference length (cells)."""
PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")
_INT = re.compile(r"[+-]?[0-9]+")
_LENGTH = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _table(free, blocked) -> np.ndarray:
    """A lookup from ASCII code to 0 (free), 1 (blocked) or 2 (not a cell of the format)."""
    t = np.full(256, 2, dtype=np.uint8)
    t[[ord(c) for c in free]] = 0
    t[[ord(c) for c in blocked]] = 1
    return t


_MOVINGAI = _table(PASSABLE, BLOCKED)
_ASCII = _table(".*SG", "#")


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
    notes: tuple[str, ...] = ()
    """One line each about what was read but not used (text after a MovingAI map's rows), for a
    command to print; empty when the whole file was the map."""

    def __post_init__(self):  # the grid as a C-contiguous 2-D bool array (ConfigError otherwise)
        object.__setattr__(self, "occupancy", check_grid("occupancy", self.occupancy))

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
    """The map file the scenario is of (the file's second field, as written)."""
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    length: float
    """The file's optimal path length (cost 1 and sqrt(2), no corner cutting)."""
    length_tolerance: float = MIN_LENGTH_TOLERANCE
    """How far a computed optimal length may lie from :attr:`length` and agree with it: half a
    unit in the last place the file prints (``126.225``: 5e-4), at least
    :data:`MIN_LENGTH_TOLERANCE` (``126.22539674``: 1e-4)."""


class ScenarioList(list):
    """The scenarios of a file (a list of :class:`Scenario`), with :attr:`notes`: one line each
    about text after the last scenario that was ignored."""

    notes: tuple[str, ...] = ()


def _path(value, field: str = "path") -> Path:
    """``value`` as a Path if it is a str or an os.PathLike naming a str path; ConfigError otherwise."""
    try:
        if isinstance(value, (str, os.PathLike)):
            return Path(value)
    except TypeError:  # a PathLike of bytes
        pass
    raise ConfigError(field, type(value).__name__, "a file path (a str or os.PathLike)")


def _gridmap(value, field: str = "gmap") -> GridMap:
    if not isinstance(value, GridMap):
        raise ConfigError(field, type(value).__name__, "a gridnav.maps.GridMap (gridnav.maps.load_map)")
    return value


def _generator(value) -> np.random.Generator:
    if not isinstance(value, np.random.Generator):
        raise ConfigError("rng", type(value).__name__, "a numpy.random.Generator (numpy.random.default_rng(seed))")
    return value


def load_map(path, threshold: float = 0.5, unknown_blocked: bool = True) -> GridMap:
    """The map in ``path``, by its suffix: ``.map`` (MovingAI), ``.yaml``/``.yml`` (ROS
    map_server, with its image), ``.png``/``.pgm`` (an image, dark = blocked below
    ``threshold``, in [0, 1], of its maxval), anything else an ASCII map. MapError for a bad
    file, ConfigError for a bad argument."""
    p = _path(path)
    threshold = check_number("threshold", threshold, 0.0, 1.0)
    check_bool("unknown_blocked", unknown_blocked)
    check_regular(p, "map", MapError)
    suffix = p.suffix.lower()
    if suffix == ".map":
        return _movingai(p)
    if suffix in (".yaml", ".yml"):
        return _ros(p, unknown_blocked)
    if suffix in (".png", ".pgm"):
        samples, maxval = read_pixels(p)
        return GridMap(np.ascontiguousarray((samples[..., 0] < threshold * maxval)[::-1]), "image", p)
    return _ascii(p)


def _cells(p: Path, rows: list[str], w: int, table: np.ndarray, legend: str) -> np.ndarray:
    """(H, W) bool, True = blocked, of equal-length ``rows`` (row 0 at the top, returned
    north-up), each character looked up in ``table``; MapError naming the row and column of
    the first character that is not a cell."""
    h = len(rows)
    flat = "".join(rows)
    try:
        codes = np.frombuffer(flat.encode("ascii"), dtype=np.uint8).reshape(h, w)
    except UnicodeEncodeError as exc:
        r, c = divmod(exc.start, w)
        raise _bad(p, f"row {r + 1}, column {c + 1} holds {flat[exc.start]!r}; {legend}") from None
    kind = table[codes]
    odd = np.flatnonzero(kind.ravel() == 2)
    if len(odd):
        r, c = divmod(int(odd[0]), w)
        raise _bad(p, f"row {r + 1}, column {c + 1} holds {flat[odd[0]]!r}; {legend}")
    return np.ascontiguousarray((kind == 1)[::-1])


def _movingai_header(p: Path, text: str) -> tuple[int, int, int]:
    """(height, width, offset of the first map row) from the header's lines up to ``map``."""
    head, pos = {}, 0
    for _ in range(4):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        key, _, value = text[pos:end].strip().partition(" ")
        head[key], pos = value.strip(), end + 1
        if key == "map":
            break
    if head.get("type") != "octile" or "map" not in head:
        raise _bad(p, "has not the MovingAI header (type octile, height H, width W, map)")
    if not all(_INT.fullmatch(head.get(k, "")) for k in ("height", "width")):
        raise _bad(p, "has no integer height and width in its header")
    h, w = int(head["height"]), int(head["width"])
    _check_size(p, h, w)
    return h, w, pos


def _movingai(p: Path) -> GridMap:
    text = read_text(p, "map", MapError, MAP_MAX_BYTES)
    h, w, pos = _movingai_header(p, text)
    header_lines = text.count("\n", 0, pos)
    body = text[pos:].split("\n", h)  # the h rows, then whatever follows them
    rows = [r[:-1] if r.endswith("\r") else r for r in body[:h]]
    rest = body[h] if len(body) > h else ""
    filled = next((r for r, row in enumerate(rows) if not row.strip()), len(rows))  # a map row is never blank
    if filled < h:
        raise _bad(p, f"has {filled} map rows, its header says {h} (truncated?)")
    ragged = next((r for r, row in enumerate(rows) if len(row) != w), None)
    if ragged is not None:
        raise _bad(p, f"row {ragged + 1} has {len(rows[ragged])} cells, the header says {w}")
    occ = _cells(p, rows, w, _MOVINGAI, "MovingAI cells are . G S @ O T W")
    notes = ()
    if m := re.search(r"\S", rest):
        line = header_lines + h + 1 + rest.count("\n", 0, m.start())
        first = rest[m.start():].split("\n", 1)[0].strip()
        notes = (f"map: {str(p)!r} has text after its {h} map rows, from line {line} "
                 f"({first[:40]!r}{'...' if len(first) > 40 else ''}); it is ignored",)
    return GridMap(occ, "movingai", p, notes=notes)


def _ros(p: Path, unknown_blocked: bool) -> GridMap:
    f = ros_fields(p)
    image = image_path(p, f["image"])
    why = regular_problem(image)
    if why:
        why = why if os.path.lexists(image) else "is not there"
        raise _bad(p, f"names the image {f['image']!r}, which {why}")
    samples, maxval = read_pixels(image, "rgba")
    values = occupancy_values(samples, maxval, f)
    occ = (values == 100) | ((values == -1) if unknown_blocked else False)
    return GridMap(np.ascontiguousarray(occ[::-1]), "ros", p, f["resolution"], f["origin"])


def _ascii(p: Path) -> GridMap:
    text = read_text(p, "map", MapError, MAP_MAX_BYTES, max_lines=4 * MAX_SIDE, max_line_bytes=2 * MAX_SIDE)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise _bad(p, "is empty")
    _check_size(p, len(lines), len(lines[0]))
    ragged = next((r for r, line in enumerate(lines) if len(line) != len(lines[0])), None)
    if ragged is not None:
        raise _bad(p, f"row {ragged + 1} has {len(lines[ragged])} cells, expected {len(lines[0])} (ragged rows)")
    return GridMap(_cells(p, lines, len(lines[0]), _ASCII, "ASCII maps use # . * S G"), "ascii", p)


def ros_image(path) -> Path | None:
    """The image file a ROS map YAML at ``path`` names (an absolute path, or one beside the
    YAML), or None when ``path`` is not a ``.yaml``/``.yml`` file whose keys read
    (:func:`load_map` then says what is wrong)."""
    p = _path(path)
    if p.suffix.lower() not in (".yaml", ".yml") or regular_problem(p):
        return None
    try:
        return image_path(p, ros_fields(p)["image"])
    except MapError:
        return None


def occupancy_sha256(occupancy) -> str:
    """The hex SHA-256 of an occupancy grid: its ``H x W`` cells as bytes (1 blocked, 0 free),
    ``[y, x]`` in gridnav's frame, row y = 0 (south) first. Two maps with the same digest and
    shape are the same world, whatever file they came from. ConfigError unless ``occupancy``
    is a 2-D grid."""
    return hashlib.sha256(check_grid("occupancy", occupancy).view(np.uint8).tobytes()).hexdigest()


def default_distance(gmap: GridMap) -> float:
    """The least start-goal distance on ``gmap`` when none is given: a quarter of its shorter side, in cells."""
    gmap = _gridmap(gmap)
    return min(gmap.width, gmap.height) / 4


class MapSampler:
    """Start and goal pairs drawn on one map under one diagonal rule: the one drawer of
    gridnav's map worlds (:func:`draw_world`, map datasets, DAgger on a map). Built once per map
    (its free cells and their connected components); each :meth:`draw` costs the free cells
    of one component. MapError when no two free cells are connected under the rule;
    ConfigError for a bad argument."""

    def __init__(self, gmap: GridMap, diagonal: str = "free"):
        occ = _gridmap(gmap).occupancy
        if occ.size > MAX_CELLS:
            raise ConfigError("gmap.occupancy", f"a grid of {occ.size} cells", f"at most {MAX_CELLS} cells")
        rule = rule_code(diagonal)
        self.gmap, self.diagonal = gmap, diagonal
        flat = free_cells(occ)  # the free cells, y * w + x ascending, int32 (< MAX_CELLS)
        if not len(flat):
            raise _bad(gmap.path, "has no free cell")
        labels = np.empty(occ.size, dtype=np.int32)
        count = components(occ, rule, labels, np.empty(occ.size, dtype=np.int32))
        lab = labels[flat]
        del labels
        # each component's cells, in free-cell order: order[first[c]:first[c + 1]]
        self._order, self._first = component_order(lab, count)
        if np.diff(self._first).max() < 2:
            raise _bad(gmap.path, f"has no start and goal: no two free cells are connected under diagonal rule "
                                  f"{diagonal!r}")
        self._flat, self._lab = flat, lab  # with the order, 12 bytes a free cell

    def reaches(self, start, goal) -> bool:
        """Whether cells ``start`` and ``goal`` ((x, y) pairs inside the map) are both free and
        connected under the rule."""
        h, w = self.gmap.occupancy.shape
        ks = []
        for name, cell in (("start", start), ("goal", goal)):
            x, y = check_cell_inside(name, cell, (h, w))
            k = int(np.searchsorted(self._flat, y * w + x))
            if k == len(self._flat) or self._flat[k] != y * w + x:
                return False
            ks.append(k)
        return bool(self._lab[ks[0]] == self._lab[ks[1]])

    def default_distance(self) -> float:
        """:func:`default_distance` of the map."""
        return default_distance(self.gmap)

    def draw(self, rng: np.random.Generator, min_distance: float | None = None,
             max_attempts: int = 100) -> tuple[tuple[int, int], tuple[int, int]]:
        """(start, goal): a goal drawn uniformly among the free cells, then a start among the
        other free cells that reach it under the rule and lie at least ``min_distance`` (default
        :meth:`default_distance`; a finite number >= 0) from it, by ``rng``; a new goal when
        there is none, up to ``max_attempts`` (1 to 10^6) goals (MapError after that)."""
        rng = _generator(rng)
        least = self.default_distance() if min_distance is None else check_number("min_distance", min_distance, 0.0)
        max_attempts = check_int("max_attempts", max_attempts, 1, MAX_ATTEMPTS)
        flat, w = self._flat, self.gmap.occupancy.shape[1]
        for _ in range(max_attempts):
            k = int(rng.integers(len(flat)))
            gy, gx = divmod(int(flat[k]), w)
            members = self._order[self._first[self._lab[k]]:self._first[self._lab[k] + 1]]
            far = far_cell(flat, members, w, gx, gy, least * least, -1)  # how many lie far enough
            if far:
                y, x = divmod(int(far_cell(flat, members, w, gx, gy, least * least, int(rng.integers(far)))), w)
                return (x, y), (gx, gy)
        raise _bad(self.gmap.path, f"gave no start and goal {least:g} cells apart and connected in {max_attempts} draws")


def draw_world(gmap: GridMap, rng: np.random.Generator, diagonal: str = "free", min_distance: float | None = None,
               max_attempts: int = 100) -> GridWorld:
    """A world on ``gmap``: start and goal drawn by :meth:`MapSampler.draw` (a goal uniformly
    among its free cells, then a start among the free cells that reach it under ``diagonal``
    and lie at least ``min_distance``, default a quarter of the shorter side, from it; a new
    goal when there is none, up to ``max_attempts`` goals, MapError after that)."""
    _gridmap(gmap)
    _generator(rng)
    start, goal = MapSampler(gmap, diagonal).draw(rng, min_distance, max_attempts)
    return GridWorld(gmap.occupancy, start, goal)


def _tolerance(length: str) -> float:
    """Half a unit in the last place ``length`` prints, at least :data:`MIN_LENGTH_TOLERANCE`."""
    return max(0.5 * 10.0 ** min(Decimal(length).as_tuple().exponent, 300), MIN_LENGTH_TOLERANCE)


def _scenario(p: Path, cells: list[str], n: int) -> Scenario:
    """The scenario of line ``n``'s 9 fields (bucket, map, width, height, start x, start y, goal
    x, goal y, length; x and y from the top left)."""
    if len(cells) != 9:
        raise _bad(p, f"line {n} has {len(cells)} fields, a scenario has 9")
    ints = [cells[i].strip() for i in (0, 2, 3, 4, 5, 6, 7)]
    length = cells[8].strip()
    if not all(_INT.fullmatch(v) for v in ints) or not _LENGTH.fullmatch(length):
        raise _bad(p, f"line {n} has a field that is not a number")
    bucket, w, h, sx, sy, gx, gy = (int(v) for v in ints)
    _check_size(p, h, w)
    if not all(0 <= x < w for x in (sx, gx)) or not all(0 <= y < h for y in (sy, gy)) \
            or not math.isfinite(float(length)):
        raise _bad(p, f"line {n}: a start or goal outside its {w} x {h} map, or a bad length")
    return Scenario(bucket, cells[1], w, h, (sx, h - 1 - sy), (gx, h - 1 - gy), float(length), _tolerance(length))


def _fields(line: str) -> list[str]:
    return line.split("\t") if "\t" in line else line.split()


def _trailer_note(p: Path, lines: list[str], i: int) -> str:
    """The note on the text from line ``i + 1`` on, after the last scenario; MapError if a
    scenario follows it (then it is a bad line among the scenarios, not a trailer)."""
    def scenario_like(line: str) -> bool:
        cells = _fields(line)
        return len(cells) == 9 and _INT.fullmatch(cells[0].strip()) is not None

    later = next((j for j in range(i + 1, len(lines)) if scenario_like(lines[j])), None)
    if later is not None:
        raise _bad(p, f"line {i + 1} is not a scenario, and scenarios follow it (line {later + 1})")
    first = lines[i].strip()
    return (f"map: {str(p)!r} has text after its last scenario, from line {i + 1} "
            f"({first[:40]!r}{'...' if len(first) > 40 else ''}); it is ignored")


def load_scenarios(path) -> ScenarioList:
    """The problems of a MovingAI ``.scen`` file (``version 1``), start and goal in gridnav's
    frame, each with its reference length's tolerance; text after the last scenario (a
    citation block) is ignored and said in the list's ``notes``. MapError for a bad file,
    ConfigError for a bad argument."""
    p = _path(path)
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in
             read_text(p, "map", MapError, SCEN_MAX_BYTES, max_lines=SCEN_MAX_LINES).split("\n")]
    top = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if top is None or lines[top].split()[:1] != ["version"] or lines[top].split()[1:2] not in (["1"], ["1.0"]):
        raise _bad(p, "does not start with 'version 1' (a MovingAI scenario file)")
    out = ScenarioList()
    for i in range(top + 1, len(lines)):
        if not lines[i].strip():
            continue
        cells = _fields(lines[i])
        if not _INT.fullmatch(cells[0].strip()):
            out.notes = (_trailer_note(p, lines, i),)
            break
        out.append(_scenario(p, cells, i + 1))
    return out


def scenario_map_mismatch(scenarios, map_path) -> str | None:
    """None when every scenario names the map file ``map_path`` (by file name: the folders a
    scenario file may give, ``maps/dao/arena.map``, are dropped), else one line saying how many
    do not and the first name they give."""
    name = _path(map_path, "map_path").name
    if not isinstance(scenarios, (list, tuple)) or not all(isinstance(s, Scenario) for s in scenarios):
        raise ConfigError("scenarios", type(scenarios).__name__, "a list of gridnav.maps.Scenario (load_scenarios)")
    other = [s.map_name for s in scenarios if s.map_name.replace("\\", "/").rsplit("/", 1)[-1] != name]
    if not other:
        return None
    return f"{len(other)} of {len(scenarios)} scenarios are of the map {other[0]!r}, not {name!r}"
