"""Labelled datasets: the expert's rollouts as a table, presets, and files.

One row per step of each run's expert path (the goal cell excluded), with the paper's Table 1
columns plus ``optimal_actions``, the bitmask of every optimal move at that cell from the goal's
distance field (the same for every expert; the recorded ``action``, the expert's choice, is
always one of them). The expert (:data:`EXPERTS`) decides which optimal path a run follows:

- ``paper``: the paper's A* (:mod:`gridnav.paper_expert`): one forward search per run from the
  start; the rows are that path's cells and the labels its moves. The presets' expert, so they
  give the paper's labels.
- ``bearing``: from the start, always the optimal move closest to the goal bearing
  (:func:`gridnav.directions.closest_to_bearing`, the evaluation expert's rule). Its label is a
  function of the cell and the goal alone, never of where the run started. The default
  elsewhere: what a policy sees (the goal bearing) decides every tie, and a learned policy is
  scored in closed loop against the same rule.
- ``astar-goal``: gridnav's reverse A* (:func:`gridnav.expert.search_kernel`), every dataset's
  expert before gridnav 0.2 (files without an ``expert`` field were made with it). Kept so those
  datasets can be rebuilt, not recommended: its tie-break depends on where the start is (on an
  empty 20x20 grid with a fixed goal the move at a cell changes with the start at 51.5% of
  cells), which no feature can see.

Run ``r`` of a dataset with seed ``s`` draws from
``Generator(PCG64(SeedSequence(s).spawn(runs)[r]))``, so the table is the same for any number
of workers and :func:`rebuild_world` rebuilds any run's world from (config, run_id).

A dataset on a map (:attr:`DatasetConfig.map`, a :class:`DatasetMap`) has the map itself for
every run's grid and run ``r``'s start and goal drawn on it from the same stream by
:class:`gridnav.maps.MapSampler`; its metadata records the map (file name, the SHA-256 of the
occupancy, its shape), never the cells, so rebuilding its worlds needs the map again
(:func:`with_map`), checked against the record.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from itertools import tee
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pandas as pd

from ._version import __version__
from .errors import ConfigError, DatasetError, OutputPathError, WorldGenerationError
from .directions import closest_to_bearing_one, rule_code
from .expert import (_DX, _DY, Workspace, astar, distance_kernel, optimal_moves, search_kernel,
                     trace_path)
from .paper_expert import paper_astar, paper_clean, paper_scratch, paper_search_optimal
from .datafile import METADATA_KEY, read_dataset
from .files import AtomicFile, check_out_path, utf8_name
from .interrupts import check as check_interrupt
from .maps import GridMap, MapSampler
from .mapdata import DatasetMap
from .parallel import local_or
from .rowkernels import bearing_path, bearing_table, runs_kernel, write_rows
from .sensors import check_rays, goal_features, ray_counts, ray_readings, ray_vectors, sensor_columns
from .validate import MAX_RUNS, MAX_SEED, check_choice, check_int
from .world import GridWorld, WorldConfig, failure_message, generate_world, kernel_args
from .columns import (  # noqa: F401  (the column schema, gridnav/columns.py; its names stay importable from here)
    COLUMN_RULES, COLUMNS, DTYPES, FLOAT_SENSOR, MAX_SIZE, PAPER_COLUMNS, SENSOR_COLUMNS, ColumnRule, column_rules,
    columns, dtypes, frame_rays,
)

FORMATS = ("parquet", "csv")
EXPERTS: tuple[str, ...] = ("paper", "bearing", "astar-goal")
"""Which optimal path a run's rows follow (module docstring); index = the kernel's code."""
LEGACY_EXPERT = "astar-goal"
"""The expert of a dataset whose metadata names none (written before the field existed)."""
ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class DatasetConfig:
    """What to generate. Validated on construction (ConfigError names the field)."""

    runs: int
    """Number of worlds (runs), each driven once from start to goal by the expert (> 0)."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """How each run's world is drawn."""
    seed: int = 0
    """Root of every run's random stream (0 <= seed < 2**63)."""
    workers: int = 1
    """Worker processes; the output does not depend on it."""
    expert: str = "bearing"
    """Which optimal path each run follows and labels (:data:`EXPERTS`, module docstring)."""
    rays: int = 8
    """Range sensors per row (:data:`gridnav.sensors.RAYS`: 8, 16 or 32); columns sensor_0..rays-1."""
    map: DatasetMap | None = None
    """The map every run's world lies on (start and goal drawn on it), or None: random worlds.
    On a map only ``world.diagonal`` and ``world.max_attempts`` apply."""

    def __post_init__(self):
        check_choice("expert", self.expert, EXPERTS)
        check_rays(self.rays)
        check_int("runs", self.runs, 1, MAX_RUNS)
        check_int("seed", self.seed, 0, MAX_SEED)
        check_int("workers", self.workers, 1, 256)
        if not isinstance(self.world, WorldConfig):
            raise ConfigError("world", self.world, "a WorldConfig")
        if self.map is not None and not isinstance(self.map, DatasetMap):
            raise ConfigError("map", type(self.map).__name__, "a DatasetMap (DatasetMap.of(load_map(path))) or None")

    @property
    def cells(self) -> int:
        """Cells of every run's grid: the map's, else size x size."""
        return self.map.height * self.map.width if self.map is not None else self.world.size * self.world.size

    def to_dict(self) -> dict:
        d = {"runs": self.runs, "world": self.world.to_dict(), "seed": self.seed, "workers": self.workers,
             "expert": self.expert}
        d = d if self.rays == 8 else {**d, "rays": self.rays}  # 8 rays: the same metadata as before
        return d if self.map is None else {**d, "map": self.map.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> "DatasetConfig":
        """The config of ``to_dict``; without ``expert`` (files before the field) the legacy
        expert, :data:`LEGACY_EXPERT`, which made them."""
        return cls(runs=d["runs"], world=WorldConfig.from_dict(d["world"]), seed=d["seed"],
                   workers=d.get("workers", 1), expert=d.get("expert", LEGACY_EXPERT), rays=d.get("rays", 8),
                   map=DatasetMap.from_dict(d["map"]) if d.get("map") is not None else None)


PRESETS: dict[str, DatasetConfig] = {
    "paper-3k": DatasetConfig(runs=3000, expert="paper"),
    "paper-10k": DatasetConfig(runs=10000, expert="paper"),
    "paper-10k-3walls": DatasetConfig(runs=10000, world=WorldConfig(wall_count=3), expert="paper"),
}
"""The paper's Table 2 datasets, labelled by the paper's expert (goal direction is a
training-time choice, not a file)."""


def preset(name: str) -> DatasetConfig:
    """The named preset; ConfigError listing the known names otherwise."""
    return PRESETS[check_choice("preset", name, PRESETS)]


def run_rng(seed: int, run_id: int) -> np.random.Generator:
    """Run ``run_id``'s generator: a child of ``SeedSequence(seed)``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run_id,))))


def check_config(config) -> DatasetConfig:
    """``config`` if it is a DatasetConfig (a ConfigError otherwise)."""
    if not isinstance(config, DatasetConfig):
        raise ConfigError("config", type(config).__name__, "a DatasetConfig (gridnav.dataset.preset or DatasetConfig(...))")
    return config


def with_map(config: DatasetConfig, gmap: GridMap | None) -> DatasetConfig:
    """``config`` of a dataset read from a file, with the map its runs lie on attached, so its
    worlds can be rebuilt: ``gmap`` must be the recorded map (same SHA-256 and shape), and
    None is allowed only for a random-world dataset. DatasetError otherwise."""
    check_config(config)
    if gmap is None:
        if config.map is not None and config.map.source is None:
            raise config.map.missing()
        return config
    if config.map is None:
        raise DatasetError(f"dataset: its runs are random worlds, not worlds on a map; drop the map "
                           f"{str(gmap.path)!r}")
    got = DatasetMap.of(gmap, config.map.min_distance)  # the same cells under another file name: the same map
    if (got.sha256, got.height, got.width) != (config.map.sha256, config.map.height, config.map.width):
        raise DatasetError(f"dataset: its runs lie on the map {config.map.describe()}, but {str(gmap.path)!r} is "
                           f"another map ({got.width} x {got.height}, sha256 {got.sha256[:12]}...)")
    return replace(config, map=replace(config.map, source=gmap))


def map_worlds(config: DatasetConfig, rngs) -> list[GridWorld]:
    """One world on ``config``'s map per generator of ``rngs``: start and goal drawn by
    :class:`gridnav.maps.MapSampler` under ``config.world``'s rule with the map's least
    distance (the dataset's runs from :func:`run_rng`; DAgger's evaluation worlds from the
    evaluation streams)."""
    gmap = config.map.require_source()
    sampler = MapSampler(gmap, config.world.diagonal)
    occ = np.ascontiguousarray(gmap.occupancy, dtype=np.bool_)
    return [GridWorld(occ, *sampler.draw(rng, config.map.min_distance, config.world.max_attempts)) for rng in rngs]


def rebuild_worlds(config: DatasetConfig, run_ids) -> list[GridWorld]:
    """The exact worlds of runs ``run_ids`` of a dataset generated with ``config`` (a map
    dataset's config needs its map attached: :func:`with_map`)."""
    check_config(config)
    ids = [check_int("run_id", r, 0, config.runs - 1) for r in run_ids]
    if config.map is not None:
        return map_worlds(config, (run_rng(config.seed, r) for r in ids))
    return [generate_world(config.world, run_rng(config.seed, r)) for r in ids]


def rebuild_world(config: DatasetConfig, run_id: int):
    """The exact world of run ``run_id`` of a dataset generated with ``config`` (a map
    dataset's config needs its map attached: :func:`with_map`; DatasetError otherwise)."""
    check_int("run_id", run_id, 0, check_config(config).runs - 1)
    if config.map is not None:
        return rebuild_worlds(config, [run_id])[0]
    return generate_world(config.world, run_rng(config.seed, run_id))


def expert_path(world, expert: str = "bearing", diagonal: str = "free") -> list[tuple[int, int]]:
    """The cells, start to goal, that ``expert`` (:data:`EXPERTS`) drives in ``world``: the
    path a dataset run in this world would label. NoPathError when the goal is unreachable."""
    check_choice("expert", expert, EXPERTS)
    if expert == "paper":
        return [tuple(int(v) for v in c) for c in paper_astar(world.occupancy, world.start, world.goal, diagonal)]
    if expert == "astar-goal":
        return astar(world.occupancy, world.start, world.goal, diagonal)
    masks = optimal_moves(world.occupancy, world.goal, diagonal)
    (x, y), (gx, gy) = world.start, world.goal
    if masks[y, x] == 0 and (x, y) != (gx, gy):
        astar(world.occupancy, world.start, world.goal, diagonal)  # raises NoPathError
    cells = [(int(x), int(y))]
    while (x, y) != (gx, gy):
        a = closest_to_bearing_one(int(masks[y, x]), float(goal_features(x, y, gx, gy)[1]))
        x, y = x + int(_DX[a]), y + int(_DY[a])
        cells.append((int(x), int(y)))
    return cells


def _chunk_frame(config: DatasetConfig, lo: int, hi: int) -> pd.DataFrame:
    """Rows of runs lo..hi-1 (timestamp left at 0), in run order."""
    if config.map is not None:
        return _map_chunk_frame(config, lo, hi)
    w = config.world
    args = kernel_args(w)
    ws = Workspace(w.size * w.size)
    btab = bearing_table(w.size)
    v = ray_vectors(config.rays) if config.rays != 8 else np.empty((0, 2))
    vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    parts = []
    r = lo
    while r < hi:
        cap = max((hi - r) * 16, w.size * w.size)
        buf = dict(run=np.empty(cap, np.int64), x=np.empty(cap, np.int64), y=np.empty(cap, np.int64),
                   sens=np.empty((cap, config.rays), np.int64 if config.rays == 8 else np.float64),
                   act=np.empty(cap, np.int64),
                   mask=np.empty(cap, np.int64), gx=np.empty(cap, np.int64), gy=np.empty(cap, np.int64))
        fail = np.full(3, -1, dtype=np.int64)
        nxt, rows = runs_kernel(config.seed, r, hi, *args, w.max_attempts, w.block_size,
                                  EXPERTS.index(config.expert), btab, vx, vy, *ws.arrays(), ws.path_x, ws.path_y, *buf.values(), fail)
        if fail[0] >= 0:
            raise WorldGenerationError(f"run {fail[0]}: " + failure_message(w, int(fail[1]), int(fail[2])))
        parts.append({k: v[:rows] for k, v in buf.items()})
        r = nxt
    return _frame(config, parts)


def _frame(config: DatasetConfig, parts: list[dict]) -> pd.DataFrame:
    """The rows of the buffers ``parts`` (run, x, y, sens, act, mask, gx, gy) as a frame."""
    b = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    distance, direction = goal_features(b["x"], b["y"], b["gx"], b["gy"])
    cols = {"timestamp": np.zeros(len(b["run"]), np.int64), "run_id": b["run"],
            "position_x": b["x"], "position_y": b["y"],
            **{c: b["sens"][:, i] for i, c in enumerate(sensor_columns(config.rays))},
            "distance_to_goal": distance, "goal_direction": direction,
            "action": b["act"], "optimal_actions": b["mask"]}
    types = dtypes(config.rays)
    return pd.DataFrame({c: np.asarray(v).astype(types[c], copy=False) for c, v in cols.items()})


def _map_chunk_frame(config: DatasetConfig, lo: int, hi: int) -> pd.DataFrame:
    """Rows of runs lo..hi-1 of a map dataset: each run's start and goal drawn on the map
    (:class:`gridnav.maps.MapSampler`, the run's stream), its goal's distance field
    (:func:`gridnav.expert.distance_kernel`) for the optimal moves, and the same expert
    paths, sensors and row rule as the random worlds' kernel."""
    gmap = config.map.require_source()
    occ = np.ascontiguousarray(gmap.occupancy, dtype=np.bool_)
    h, w = occ.shape
    ncell = h * w
    rule = rule_code(config.world.diagonal)
    expert = EXPERTS.index(config.expert)
    sampler = MapSampler(gmap, config.world.diagonal)
    g, reach = np.empty(ncell), np.empty(ncell, dtype=np.bool_)
    stack, moves = np.empty((3, 8 * ncell + 1), dtype=np.int64), np.empty(ncell, dtype=np.int64)
    cx, cy = np.tile(np.arange(w, dtype=np.int64), h), np.repeat(np.arange(h, dtype=np.int64), w)
    px, py = np.empty(ncell, dtype=np.int64), np.empty(ncell, dtype=np.int64)
    pmask = np.empty(ncell, dtype=np.int64)
    no_table = np.empty((0, 0))
    if expert == 0:
        scratch = paper_scratch(h, w)
        paper_clean(scratch[0])
    elif expert == 2:
        ws = Workspace(ncell)
    v = ray_vectors(config.rays) if config.rays != 8 else None
    parts = []
    for r in range(lo, hi):
        (sx, sy), (gx, gy) = sampler.draw(run_rng(config.seed, r), config.map.min_distance, config.world.max_attempts)
        distance_kernel(occ, gx, gy, rule, g, reach, stack, moves, cx, cy)
        if expert == 0:
            n = paper_search_optimal(occ, sx, sy, gx, gy, rule, *scratch, px, py, g, reach, pmask)
        elif expert == 1:
            n = bearing_path(occ, g, reach, sx, sy, gx, gy, rule, no_table, 0, px, py)
        else:
            search_kernel(occ, sx, sy, gx, gy, rule, False, *ws.arrays())
            n = trace_path(ws.parent, sy * w + sx, w, px, py)
        k = n - 1
        buf = dict(run=np.empty(k, np.int64), x=np.empty(k, np.int64), y=np.empty(k, np.int64),
                   sens=np.empty((k, config.rays), np.int64 if v is None else np.float64), act=np.empty(k, np.int64),
                   mask=np.empty(k, np.int64), gx=np.empty(k, np.int64), gy=np.empty(k, np.int64))
        if v is None:
            ray_counts(occ, px[:k], py[:k], buf["sens"])
        else:
            ray_readings(occ, px[:k], py[:k], np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]), buf["sens"])
        write_rows(r, n, 0, expert, occ, gx, gy, rule, w, g, reach, pmask, px, py,
                   buf["run"], buf["x"], buf["y"], buf["act"], buf["mask"], buf["gx"], buf["gy"])
        parts.append(buf)
    return _frame(config, parts)


CHUNK_CELLS = 4_000_000
"""Work per chunk, in grid cells x runs (a run's work grows with its world's cells): about
0.5 s of one core on a loaded 2-core machine, so interrupts and memory stay bounded whatever
the world size. A chunk is also one Parquet row group."""
IN_FLIGHT = 2
"""Chunks submitted ahead per worker (results waiting to be written are bounded by it)."""


def _chunk_job(job):
    return _chunk_frame(*job)


def chunk_runs_for(config: DatasetConfig, chunk_runs: int = 20000, workers: int | None = None) -> int:
    """Runs per chunk: at most ``chunk_runs`` and :data:`CHUNK_CELLS` cells of work (at least 1);
    with several workers (``config.workers``, or an executor's parallelism), small enough that
    every worker gets about four chunks."""
    workers = config.workers if workers is None else workers
    n = max(1, min(chunk_runs, CHUNK_CELLS // config.cells))
    if workers > 1:  # enough chunks to keep every worker busy
        n = min(n, max(256, -(-config.runs // (4 * workers))))
    return n


def _chunks(config: DatasetConfig, chunk_runs: int, workers: int | None = None) -> Iterator[tuple[int, int]]:
    """(lo, hi) run ranges of the chunks, lazily (nothing is built per run up front)."""
    n = chunk_runs_for(config, chunk_runs, workers)
    return ((lo, min(lo + n, config.runs)) for lo in range(0, config.runs, n))


def iter_chunks(config: DatasetConfig, chunk_runs: int = 20000,
                progress: ProgressFn | None = None, executor=None) -> Iterator[pd.DataFrame]:
    """The dataset as consecutive frames (chunks of :func:`chunk_runs_for` runs), in run order,
    with global timestamps. Chunks are made lazily, at most ``IN_FLIGHT x workers`` ahead of the
    consumer, so memory stays bounded by the chunk size whatever ``config.runs`` is.
    ``executor`` (:mod:`gridnav.parallel`, e.g. Ray) runs the chunks instead of the local pool
    of ``config.workers`` processes; the frames are the same."""
    check_config(config)
    if config.map is not None:
        MapSampler(config.map.require_source(), config.world.diagonal)  # a map with no start and goal fails here, once
    workers = None if executor is None else executor.parallelism
    offset = 0
    done = 0

    def emit(frame, hi_lo):
        nonlocal offset, done
        check_interrupt()  # an interrupt whose exception was swallowed still stops the run
        frame["timestamp"] = np.arange(offset, offset + len(frame), dtype=np.int64)
        offset += len(frame)
        done += hi_lo[1] - hi_lo[0]
        if progress is not None:
            progress(done, config.runs)
        return frame

    one = config.workers == 1 or config.runs <= chunk_runs_for(config, chunk_runs)
    local_workers = 1 if one else min(config.workers, -(-config.runs // chunk_runs_for(config, chunk_runs)))
    jobs = ((config, lo, hi) for lo, hi in _chunks(config, chunk_runs, workers))  # a map dataset's carry the map
    with local_or(executor, local_workers, ahead=IN_FLIGHT) as ex:  # a local pool stops at once on an interrupt
        sent, seen = tee(jobs)  # the executor pulls a bounded window ahead; tee holds only that
        frames = ex.imap(_chunk_job, sent)
        try:
            for job, frame in zip(seen, frames):
                yield emit(frame, job[1:])
        finally:
            frames.close()  # stopped early: cancels the chunks in flight


def _metadata(config: DatasetConfig) -> dict:
    return {"config": config.to_dict(), "seed": config.seed, "gridnav_version": __version__}


def generate_dataset(config: DatasetConfig, progress: ProgressFn | None = None, executor=None) -> pd.DataFrame:
    """The whole dataset as one frame; its ``attrs['gridnav']`` holds config, seed and version
    (``executor``: as for :func:`iter_chunks`)."""
    frames = list(iter_chunks(config, progress=progress, executor=executor))
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    df.attrs["gridnav"] = _metadata(config)
    return df


def _format_for(path: Path, fmt: str | None) -> str:
    if fmt is None:
        fmt = "csv" if path.suffix.lower() == ".csv" else "parquet"
    return check_choice("format", fmt, FORMATS)


def _check_map_format(fmt: str, record) -> None:
    if fmt == "csv" and record is not None:
        raise DatasetError("dataset: a dataset on a map is written as Parquet, whose metadata records the map "
                           "(CSV holds no metadata)")


def _check_out(path) -> None:
    try:
        check_out_path(path)
    except OutputPathError as exc:
        raise DatasetError(str(exc)) from None


def _arrow_table(df: pd.DataFrame, meta: dict | None):
    import pyarrow as pa

    table = pa.Table.from_pandas(df[columns(frame_rays(df))], preserve_index=False)
    schema_meta = dict(table.schema.metadata or {})
    schema_meta.pop(b"pandas", None)
    if meta is not None:
        schema_meta[METADATA_KEY] = json.dumps(meta).encode()
    return table.replace_schema_metadata(schema_meta)


def save_dataset(df: pd.DataFrame, path, format: str | None = None) -> Path:
    """Write ``df`` to ``path`` atomically: Parquet (default, metadata in the file) or CSV (the
    paper's column names plus optimal_actions; no metadata). Returns the path."""
    _check_out(path)
    path = Path(path)
    fmt = _format_for(path, format)
    _check_map_format(fmt, (df.attrs.get("gridnav") or {}).get("config", {}).get("map"))
    cols = columns(frame_rays(df))
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise DatasetError(f"dataset: missing columns {', '.join(missing)}")
    with AtomicFile(path) as tmp:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pq.write_table(_arrow_table(df, df.attrs.get("gridnav")), tmp)
        else:
            df[cols].to_csv(tmp, index=False)
    return path


def write_dataset(config: DatasetConfig, path, format: str | None = None,
                  progress: ProgressFn | None = None, chunk_runs: int = 20000, executor=None) -> tuple[Path, int]:
    """Generate ``config`` straight to ``path`` chunk by chunk (bounded memory, atomic: an
    interrupted write leaves nothing at ``path``). Returns (path, rows). ``executor``: as for
    :func:`iter_chunks`."""
    check_config(config)
    _check_out(path)
    path = Path(path)
    fmt = _format_for(path, format)
    _check_map_format(fmt, config.map)
    rows = 0
    chunks = iter_chunks(config, chunk_runs, progress, executor)
    with AtomicFile(path) as tmp:
        try:
            if fmt == "parquet":
                import pyarrow.parquet as pq

                writer = None
                try:
                    for frame in chunks:
                        table = _arrow_table(frame, _metadata(config))
                        if writer is None:
                            writer = pq.ParquetWriter(tmp, table.schema)
                        writer.write_table(table)
                        rows += len(frame)
                finally:
                    if writer is not None:
                        writer.close()
            else:
                with open(tmp, "w", newline="") as fh:
                    for i, frame in enumerate(chunks):
                        frame.to_csv(fh, index=False, header=i == 0)
                        rows += len(frame)
        finally:
            chunks.close()  # on any failure, the workers stop now (not when the traceback is freed)
    return path, rows


def load_dataset(path) -> pd.DataFrame:
    """Read a dataset file (Parquet, or CSV by its ``.csv`` suffix). Every column's values are
    checked against :data:`COLUMN_RULES` before any cast, and the Parquet metadata through
    :class:`DatasetConfig`; DatasetError (naming the file, the row and the column, or the
    metadata key) otherwise. A file with no rows is a valid, empty dataset."""
    path = Path(path)
    if utf8_name(path):
        raise DatasetError(f"data: {utf8_name(path)}")
    if not path.exists():
        raise DatasetError(f"data: no such file {str(path)!r}")
    if path.is_dir():
        raise DatasetError(f"data: {str(path)!r} is a folder, not a dataset file")
    if not path.is_file():
        raise DatasetError(f"data: {str(path)!r} is not a regular file")
    return read_dataset(path, DatasetConfig)


def dataset_config(df: pd.DataFrame) -> DatasetConfig | None:
    """The DatasetConfig a loaded frame was generated with, or None (e.g. from CSV)."""
    meta = df.attrs.get("gridnav")
    return DatasetConfig.from_dict(meta["config"]) if meta else None
