"""The record of the map a dataset's runs share (:class:`DatasetMap`): what a map dataset's
metadata holds of its map, and how a record read from a file gets its map back (see
:func:`gridnav.dataset.with_map`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import ConfigError, DatasetError
from .maps import MAX_SIDE, GridMap, default_distance, occupancy_sha256
from .validate import check_int, check_number


@dataclass(frozen=True)
class DatasetMap:
    """The map a dataset's runs share, as its metadata records it: the map's identity (its
    file's name, the SHA-256 of its occupancy, :func:`gridnav.maps.occupancy_sha256`, and its
    shape) and the least start-goal distance of its draws. ``source`` (not recorded, not
    compared) is the map itself, needed to generate or rebuild the runs: :meth:`of` sets it,
    :func:`with_map` attaches it to a record read from a file after checking it is that map."""

    name: str
    """The map file's name (no folders), for messages; the digest decides identity."""
    sha256: str
    """Hex SHA-256 of the occupancy (:func:`gridnav.maps.occupancy_sha256`)."""
    height: int
    """Rows (cells along y)."""
    width: int
    """Columns (cells along x)."""
    min_distance: float
    """Least Euclidean distance between start and goal cell centres, in cells."""
    source: GridMap | None = field(default=None, compare=False, repr=False)
    """The map's occupancy (:class:`gridnav.maps.GridMap`), or None for a bare record."""

    def __post_init__(self):
        if not isinstance(self.name, str) or not 0 < len(self.name) <= 255:
            raise ConfigError("map.name", self.name, "a file name of 1 to 255 characters")
        if not (isinstance(self.sha256, str) and len(self.sha256) == 64
                and all(c in "0123456789abcdef" for c in self.sha256)):
            raise ConfigError("map.sha256", self.sha256, "64 lower-case hex digits")
        check_int("map.height", self.height, 1, MAX_SIDE)
        check_int("map.width", self.width, 1, MAX_SIDE)
        check_number("map.min_distance", self.min_distance, 0.0, math.hypot(self.height - 1, self.width - 1))
        if self.source is not None and not isinstance(self.source, GridMap):
            raise ConfigError("map.source", type(self.source).__name__, "a gridnav.maps.GridMap or None")

    @classmethod
    def of(cls, gmap: GridMap, min_distance: float | None = None) -> "DatasetMap":
        """The record of ``gmap`` (with it as ``source``); ``min_distance`` None: a quarter of
        the shorter side (:func:`gridnav.maps.default_distance`)."""
        if not isinstance(gmap, GridMap):
            raise ConfigError("map", type(gmap).__name__, "a gridnav.maps.GridMap (gridnav.maps.load_map)")
        least = default_distance(gmap) if min_distance is None else min_distance
        return cls(gmap.path.name or str(gmap.path), occupancy_sha256(gmap.occupancy), gmap.height, gmap.width,
                   float(least), gmap)

    def missing(self) -> DatasetError:
        """The error of a record whose map is needed but not attached."""
        return DatasetError(f"dataset: its runs lie on the map {self.describe()}; give that map (the CLI: --map; "
                            "gridnav.dataset.with_map) to rebuild its worlds")

    def require_source(self) -> GridMap:
        """The map itself; DatasetError (:meth:`missing`) when only the record is there."""
        if self.source is None:
            raise self.missing()
        return self.source

    def describe(self) -> str:
        return f"{self.name!r} ({self.width} x {self.height}, sha256 {self.sha256[:12]}...)"

    def to_dict(self) -> dict:
        return {"name": self.name, "sha256": self.sha256, "height": self.height, "width": self.width,
                "min_distance": self.min_distance}

    @classmethod
    def from_dict(cls, d: dict) -> "DatasetMap":
        if not isinstance(d, dict) or set(d) != {"name", "sha256", "height", "width", "min_distance"}:
            raise ConfigError("map", d if not isinstance(d, dict) else sorted(d),
                              "an object with name, sha256, height, width and min_distance")
        return cls(d["name"], d["sha256"], d["height"], d["width"], d["min_distance"])
