"""Reading dataset files with every value checked: the schema, the metadata, and the range and
finiteness of each column (:data:`gridnav.dataset.COLUMN_RULES`) before any cast.

A problem raises :class:`~gridnav.errors.DatasetError`, one line naming the file, the row (CSV:
the line of the file) and the column, or the metadata key. Nothing here wraps or clips a value.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .columns import PAPER_COLUMNS, column_rules, columns
from .directions import DX, DY
from .errors import ConfigError, DatasetError
from .reading import bounded_stream
from .sensors import RAYS, ray_vectors, sensor_columns
from .validate import MAX_RUNS, MAX_SIZE
from .world import WorldConfig

METADATA_KEY = b"gridnav"
"""The Parquet schema-metadata key of gridnav's JSON (config, seed, version)."""

_TOLERANCE = 1e-6  # cells: how far the goal that distance and direction point to may sit off the grid
CSV_MAX_BYTES = 2**34
"""The largest CSV dataset read (16 GiB)."""
CSV_MAX_FIELDS = max(len(columns(rays)) for rays in RAYS)
"""The most fields a CSV dataset's header may have (every column of the 32-ray table); no later
line may have more than the header."""


class _Where:
    """Names a place in one file for the messages: ``data: 'f.csv' line 7, column 'action': ...``."""

    def __init__(self, path: Path, csv: bool):
        self.path, self.csv = path, csv

    def row(self, i: int) -> str:
        return f"line {i + 2}" if self.csv else f"row {i}"

    def fail(self, text: str, row: int | None = None, column: str | None = None) -> DatasetError:
        place = ", ".join(p for p in ((self.row(row) if row is not None else None),
                                      (f"column {column!r}" if column else None)) if p)
        return DatasetError(f"data: {str(self.path)!r}" + (f" {place}" if place else "") + f": {text}")


def _short(value) -> str:
    text = repr(value.item() if isinstance(value, np.generic) else value)
    return text if len(text) <= 40 else text[:37] + "..."


# ----------------------------------------------------------------------------- metadata

_REQUIRED = {"config": ("runs", "world", "seed", "workers")}
"""Config keys every gridnav file has written (a field added later may be missing from an older
file and takes its default); every WorldConfig key is required."""


def _check_keys(d, cls, key: str, where: _Where) -> None:
    if not isinstance(d, dict):
        raise where.fail(f"metadata key {key!r} is {_short(d)}, not an object")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names), key=str)
    if unknown:
        raise where.fail(f"metadata key {key + '.' + str(unknown[0])!r} is unknown")
    for name in _REQUIRED.get(key, names):
        if name not in d:
            raise where.fail(f"metadata key {key + '.' + name!r} is missing")


def check_metadata(raw: bytes, where: _Where, config_type) -> dict:
    """The file's metadata (``{"config", "seed", "gridnav_version"}``) parsed and validated
    through ``config_type`` (:class:`~gridnav.dataset.DatasetConfig`); DatasetError naming the
    bad key."""
    try:
        meta = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        raise where.fail("its metadata is not JSON") from None
    if not isinstance(meta, dict):
        raise where.fail("its metadata is not a JSON object")
    for key in sorted(set(meta) - {"config", "seed", "gridnav_version"}):
        raise where.fail(f"metadata key {key!r} is unknown")
    for key in ("config", "seed", "gridnav_version"):
        if key not in meta:
            raise where.fail(f"metadata key {key!r} is missing")
    config = meta["config"]
    _check_keys(config, config_type, "config", where)
    _check_keys(config["world"], WorldConfig, "config.world", where)
    try:
        WorldConfig.from_dict(config["world"])
    except ConfigError as exc:
        raise where.fail(f"metadata key {'config.world.' + exc.field!r}: {exc}") from None
    try:
        parsed = config_type.from_dict(config)
    except ConfigError as exc:
        raise where.fail(f"metadata key {'config.' + exc.field!r}: {exc}") from None
    except (TypeError, ValueError, KeyError) as exc:
        raise where.fail(f"metadata key 'config' is not a dataset config ({type(exc).__name__})") from None
    if isinstance(meta["seed"], bool) or meta["seed"] != parsed.seed:
        raise where.fail(f"metadata key 'seed' is {_short(meta['seed'])}, but config.seed is {parsed.seed}")
    if not isinstance(meta["gridnav_version"], str) or not 0 < len(meta["gridnav_version"]) <= 64:
        raise where.fail(f"metadata key 'gridnav_version' is {_short(meta['gridnav_version'])}, not a version string")
    return {**meta, "config": parsed.to_dict()}


# ----------------------------------------------------------------------------- columns

def _numeric(s: pd.Series, column: str, where: _Where) -> np.ndarray:
    """The column as a numpy array of numbers (int64, uint64 or float64), refusing text and
    missing values (naming the first bad row)."""
    values = s.to_numpy()
    if values.dtype.kind in "iu":
        return values
    if values.dtype.kind == "f":
        num = values.astype(np.float64, copy=False)
    elif values.dtype.kind == "b":
        raise where.fail("holds booleans, not numbers", column=column)
    else:
        try:
            num = pd.to_numeric(s, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)
        except (TypeError, ValueError):
            num = np.full(len(s), np.nan)
        bad = np.flatnonzero(np.isnan(num) & ~pd.isna(s).to_numpy())
        if len(bad):
            raise where.fail(f"{_short(values[bad[0]])} is not a number", bad[0], column)
    missing = np.flatnonzero(np.isnan(num))
    if len(missing):
        raise where.fail("the value is missing (a cut or empty field)", missing[0], column)
    return num


def _column(s: pd.Series, column: str, rule, size: int, runs: int, where: _Where) -> np.ndarray:
    """One column checked against its rule and cast to the rule's dtype."""
    lo, hi, hi_open = rule.bounds(size, runs)
    values = _numeric(s, column, where)
    integer = np.dtype(rule.dtype).kind in "iu"
    what = (f"an integer in [{lo}, {hi}]" if integer else
            f"a finite number in [{lo:g}, {hi:g}" + (")" if hi_open else "]"))
    if values.dtype.kind == "f":
        bad = ~np.isfinite(values)
        if integer:
            frac = np.flatnonzero(~bad & (values != np.floor(np.where(bad, 0.0, values))))
            if len(frac):
                raise where.fail(f"{_short(values[frac[0]])} is not an integer; expected {what}", frac[0], column)
        bad |= (values < lo) | ((values >= hi) if hi_open else (values > hi))
    else:  # exact integer comparison: no float rounding, no wrap
        bad = (values < lo) | (values > hi) if values.dtype.kind == "i" else values > hi
    first = np.flatnonzero(bad)
    if len(first):
        raise where.fail(f"{_short(values[first[0]])} is out of range; expected {what}", first[0], column)
    return values.astype(rule.dtype)


def _edge_steps(x: np.ndarray, y: np.ndarray, size: int, i: int) -> np.ndarray:
    """Cells from (x, y) to the grid's edge along direction i (the most sensor i can read)."""
    inf = np.full(len(x), np.iinfo(np.int64).max)
    sx = np.where(DX[i] > 0, size - 1 - x, x) if DX[i] else inf
    sy = np.where(DY[i] > 0, size - 1 - y, y) if DY[i] else inf
    return np.minimum(sx, sy)


def _edge_reading(x: np.ndarray, y: np.ndarray, size: int, v) -> np.ndarray:
    """The reading of a ray of step vector ``v`` (gridnav.sensors.ray_vectors) from (x, y) in an
    empty grid of side ``size``: the most it can read, (k + 1/2) / |v| - 1/2 on the axis it
    leaves by."""
    out = np.full(len(x), np.inf)
    for c, comp in ((x, v[0]), (y, v[1])):
        if comp:
            k = np.where(comp > 0, size - 1 - c, c).astype(np.float64)
            out = np.minimum(out, (k + 0.5) / abs(comp) - 0.5)
    return out


def check_frame(df: pd.DataFrame, where: _Where, size: int, runs: int) -> pd.DataFrame:
    """``df`` (as read, nothing cast) checked column by column and across columns, cast to
    :data:`~gridnav.dataset.DTYPES`, in :data:`~gridnav.dataset.COLUMNS` order."""
    names = [str(c) for c in df.columns]
    rays = max((n for n in RAYS if f"sensor_{n - 1}" in names), default=8)
    COLUMN_RULES, COLUMNS, SENSOR_COLUMNS = column_rules(rays), columns(rays), sensor_columns(rays)
    missing = [c for c in COLUMNS if c not in names and (c in PAPER_COLUMNS or c.startswith("sensor_"))]
    if missing:
        raise where.fail(f"is not a gridnav dataset (missing columns: {', '.join(missing)})")
    unknown = [c for c in names if c not in COLUMN_RULES]
    if unknown:
        raise where.fail(f"column {unknown[0]!r} is not a gridnav dataset column")
    if len(set(names)) != len(names):
        raise where.fail("has a column twice")
    out = {c: _column(df[c], c, COLUMN_RULES[c], size, runs, where) for c in COLUMNS if c in names}
    x, y = out["position_x"].astype(np.int64), out["position_y"].astype(np.int64)
    vectors = ray_vectors(rays)
    for i, c in enumerate(SENSOR_COLUMNS):
        edge = _edge_steps(x, y, size, i) if rays == 8 else _edge_reading(x, y, size, vectors[i]) + 1e-9
        bad = np.flatnonzero(out[c] > edge)
        if len(bad):
            r = bad[0]
            raise where.fail(f"{out[c][r]} reaches beyond the {size}x{size} grid from ({x[r]}, {y[r]})", r, c)
    if "optimal_actions" in out:
        bad = np.flatnonzero((out["optimal_actions"].astype(np.int64) >> out["action"].astype(np.int64)) & 1 == 0)
        if len(bad):
            r = bad[0]
            raise where.fail(f"{out['optimal_actions'][r]} does not contain the row's action "
                             f"{out['action'][r]}", r, "optimal_actions")
    d, theta = out["distance_to_goal"], out["goal_direction"]
    gx, gy = x + d * np.sin(theta), y + d * np.cos(theta)
    off = (gx < -_TOLERANCE) | (gy < -_TOLERANCE) | (gx > size - 1 + _TOLERANCE) | (gy > size - 1 + _TOLERANCE)
    bad = np.flatnonzero(off)
    if len(bad):
        raise where.fail(f"distance {d[bad[0]]!r} and direction {theta[bad[0]]!r} point outside the "
                         f"{size}x{size} grid", bad[0], "distance_to_goal")
    return pd.DataFrame(out)


def read_dataset(path: Path, config_type) -> pd.DataFrame:
    """The checked frame of the file at ``path`` (Parquet, or CSV by its suffix), with the
    metadata validated through ``config_type`` in ``attrs['gridnav']``; DatasetError if
    anything is off. A CSV is read through :func:`gridnav.reading.bounded_stream`: at most
    :data:`CSV_MAX_BYTES`, a header of at most :data:`CSV_MAX_FIELDS` fields and no line with
    more fields than the header, refused at the line that breaks a cap before pandas parses it."""
    csv = path.suffix.lower() == ".csv"
    where = _Where(path, csv)
    meta = None
    try:
        if csv:  # bounded as pandas reads it: bytes, and fields per line (checked chunk by chunk)
            with bounded_stream(path, "data", DatasetError, CSV_MAX_BYTES,
                                {"sep": b",", "max_fields": CSV_MAX_FIELDS}) as stream:
                df = pd.read_csv(stream, low_memory=False)  # pandas >= 3 parses floats exactly (round trip)
        else:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            raw = (table.schema.metadata or {}).get(METADATA_KEY)
            if raw is not None:
                meta = check_metadata(raw, where, config_type)
            df = table.to_pandas(ignore_metadata=True)
    except DatasetError:
        raise
    except Exception as exc:  # any reader failure means: not a dataset we can read
        raise DatasetError(f"data: {str(path)!r} is not a readable gridnav dataset ({type(exc).__name__})") from None
    size, runs = MAX_SIZE, MAX_RUNS
    if meta is not None:
        size, runs = meta["config"]["world"]["size"], meta["config"]["runs"]
        if meta["config"].get("map") is not None:  # a map dataset: its grid, bounded by the longer side
            size = max(meta["config"]["map"]["height"], meta["config"]["map"]["width"])
    out = check_frame(df, where, size, runs)
    if meta is not None:
        want, got = meta["config"].get("rays", 8), sum(str(c).startswith("sensor_") for c in out.columns)
        if want != got:
            raise where.fail(f"metadata key 'config.rays' is {want}, but the file has {got} sensor columns")
        out.attrs["gridnav"] = meta
    return out

