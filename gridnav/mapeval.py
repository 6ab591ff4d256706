"""Closed-loop evaluation on one map, streamed: memory follows the worlds in flight, not the
count asked for.

The episodes are either ``worlds`` starts and goals drawn on the map (world i by
``eval_rng(seed, i)``, as :func:`gridnav.maps.draw_world` draws it) or one per scenario of a
MovingAI ``.scen`` file. They run in lockstep chunks of :func:`map_chunk` worlds, each chunk
through :func:`gridnav.evaluate.run_episodes` (world i keeps its index, so its episode is the same
whatever the chunk size); a chunk's distance fields, masks and episode records are freed before
the next chunk starts, and only each episode's 9 summary numbers
(:func:`gridnav.evaluate.episode_table`) are kept for the bootstrap. Per-episode rows go out as
each chunk finishes (:func:`episode_rows_file`).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from .errors import ConfigError, MapError
from .evaluate import EvalConfig, Episode, episode_table, eval_rng, run_episodes, summarize_table
from .files import AtomicFile
from .interrupts import check as check_interrupt
from .inflation import MAX_RADIUS, InflatedWorld, inflate
from .maps import GridMap, MapSampler, Scenario
from .policy import Policy
from .validate import check_int, check_number
from .world import GridWorld

CELL_BYTES = 20
"""Bytes per map cell that one world in flight holds: its distance field (float64, 8) and
optimal-move mask (1), the expert's own mask (1) and a memory policy's belief map (mapping's
two int32 counts, 8), rounded up."""
STEP_BYTES = 600
"""Bytes of one step of an :class:`~gridnav.evaluate.Episode` record (cell, centre, readings,
move, status, the optimal mask), rounded up."""
MAP_EVAL_BUDGET = 512 * 2**20
"""Bytes of world tables and episode records in flight (:func:`world_bytes` per world). The
limit it gives, with the process's own ~0.3 GiB (numpy, numba, pandas) and the one world's
search scratch (gridnav's A*: 13 bytes a cell) on top: peak RSS under 1.5 GiB for the expert on
the grid, with scenarios or drawn worlds (their starts and goals drawn first, the map's sampler
freed before the searches), on any map up to gridnav.maps.MAX_CELLS (2^26 cells, one world in
flight; see docs/reliability.md for the figures)."""


def world_bytes(height: int, width: int) -> int:
    """Bytes one world of an ``height`` x ``width`` map holds while its episode runs: its tables
    (:data:`CELL_BYTES` a cell) and an episode record of the step cap of a start-goal pair about
    ``height + width`` moves apart (3 x that many steps, :data:`STEP_BYTES` each)."""
    h, w = check_int("height", height, 1), check_int("width", width, 1)
    return CELL_BYTES * h * w + STEP_BYTES * 3 * (h + w)


def map_chunk(height: int, width: int, budget: int = MAP_EVAL_BUDGET) -> int:
    """Worlds stepped together on an ``height`` x ``width`` map: ``budget // world_bytes``, at
    least 1 (by default: 3,956 worlds of a 32 x 32 map, 240 of 256 x 256, 5 of 2,048 x 2,048, one
    from 4,096 x 4,096 up)."""
    return max(1, check_int("budget", budget, 1) // world_bytes(height, width))


@dataclass
class MapChunk:
    """One chunk of a map evaluation: worlds ``first .. first + len(episodes) - 1``."""

    first: int
    episodes: list[Episode]
    scenarios: Sequence[Scenario] | None
    """The chunk's scenarios (None: drawn worlds)."""

    def table(self) -> dict[str, np.ndarray]:
        """The chunk's :func:`~gridnav.evaluate.episode_table` (9 numbers an episode)."""
        return episode_table(self.episodes)

    def rows(self) -> dict[str, np.ndarray]:
        """One row per episode: start_x, start_y, goal_x, goal_y (gridnav's frame), outcome,
        steps, path_length, optimal_length (gridnav's optimum) and reference_length (the
        scenario's; NaN for a drawn world)."""
        eps = self.episodes
        starts = np.array([e.world.start for e in eps], dtype=np.int64).reshape(-1, 2)
        goals = np.array([e.world.goal for e in eps], dtype=np.int64).reshape(-1, 2)
        ref = np.full(len(eps), np.nan) if self.scenarios is None else np.array([s.length for s in self.scenarios],
                                                                               dtype=np.float64)
        return {"start_x": starts[:, 0], "start_y": starts[:, 1], "goal_x": goals[:, 0], "goal_y": goals[:, 1],
                "outcome": np.array([e.outcome for e in eps], dtype=object),
                "steps": np.array([e.steps for e in eps], dtype=np.int64),
                "path_length": np.array([e.path_length for e in eps], dtype=np.float64),
                "optimal_length": np.array([e.optimal_cost for e in eps], dtype=np.float64),
                "reference_length": ref}


@dataclass
class ReferenceCheck:
    """gridnav's optimal lengths against the scenarios' reference lengths."""

    scenarios: int = 0
    mismatches: int = 0
    """Scenarios whose |optimal - reference| exceeds their ``length_tolerance`` (half a unit in
    the last digit the file prints, at least gridnav.maps.MIN_LENGTH_TOLERANCE)."""
    max_difference: float = 0.0
    tolerance_min: float = math.inf
    tolerance_max: float = 0.0

    def add(self, episodes: Sequence[Episode], scenarios: Sequence[Scenario]) -> None:
        diff = np.abs(np.array([e.optimal_cost for e in episodes]) - np.array([s.length for s in scenarios]))
        tol = np.array([s.length_tolerance for s in scenarios], dtype=np.float64)
        self.scenarios += len(diff)
        self.mismatches += int(np.count_nonzero(~(diff <= tol)))
        if len(diff):
            self.max_difference = max(self.max_difference, float(diff.max()))
            self.tolerance_min = min(self.tolerance_min, float(tol.min()))
            self.tolerance_max = max(self.tolerance_max, float(tol.max()))

    def record(self) -> dict:
        """The JSON fields: ``reference_mismatches``, ``reference_max_difference`` and the
        tolerances used, ``reference_tolerance_min`` / ``_max``."""
        return {"reference_mismatches": self.mismatches, "reference_max_difference": self.max_difference,
                "reference_tolerance_min": self.tolerance_min, "reference_tolerance_max": self.tolerance_max}


@dataclass
class MapResult:
    """What :func:`evaluate_map` returns."""

    summary: dict
    """:func:`gridnav.evaluate.summarize_table` of every episode."""
    chunk: int
    """Worlds per lockstep chunk."""
    reference: ReferenceCheck | None
    """The reference-length check (None for drawn worlds)."""
    unreachable: int = 0
    """Scenarios not run because their start or goal is blocked or cut off once the map is
    inflated for the agent's radius (0 without a radius)."""


def _check_request(gmap: GridMap, worlds, scenarios) -> int:
    """The number of episodes asked for: ``worlds`` drawn, or one per scenario (each of the map's size)."""
    if not isinstance(gmap, GridMap):
        raise ConfigError("gmap", type(gmap).__name__, "a gridnav.maps.GridMap")
    if (worlds is None) == (scenarios is None):
        raise ConfigError("worlds", worlds, "a count of drawn worlds or None with scenarios (one of the two)")
    if scenarios is None:
        return check_int("worlds", worlds, 1)
    if not len(scenarios):
        raise ConfigError("scenarios", "an empty list", "at least one scenario")
    for k, s in enumerate(scenarios):
        if not isinstance(s, Scenario):
            raise ConfigError("scenarios", type(s).__name__, "gridnav.maps.Scenario items")
        if (s.width, s.height) != (gmap.width, gmap.height):
            raise MapError(f"scen: scenario {k + 1} is of a {s.width} x {s.height} map, but {gmap.path.name!r} is "
                           f"{gmap.width} x {gmap.height}")
    return len(scenarios)


class MapWorlds:
    """The worlds of a map evaluation (and of ``gridnav record/video --map``): on the map itself, or for an agent of ``radius`` cells on
    the map inflated by it (:class:`gridnav.inflation.InflatedWorld`: the expert, the grid
    backend and the drawing use the inflated grid, a physics disc meets the raw map)."""

    def __init__(self, gmap: GridMap, rule: str, radius: float, drawn: bool):
        self.raw, self.radius = gmap.occupancy, check_number("agent_radius", radius, 0.0, MAX_RADIUS)
        self.grid = gmap if not self.radius else replace(gmap, occupancy=inflate(gmap.occupancy, self.radius))
        try:
            self.sampler = MapSampler(self.grid, rule) if drawn or self.radius else None
        except MapError as exc:
            if not self.radius:
                raise
            raise MapError(f"{exc}, once inflated by the agent's radius ({self.radius:g} cells)") from None

    def draw(self, n: int, seed: int) -> np.ndarray:
        """(n, 4) start x, y, goal x, y of the drawn worlds (world i by ``eval_rng(seed, i)``),
        all drawn up front; the sampler (12 bytes a free cell) is then freed, before any world's
        search needs the memory."""
        pairs = np.array([[*a, *b] for a, b in (self.sampler.draw(eval_rng(seed, i)) for i in range(n))],
                         dtype=np.int64).reshape(n, 4)
        self.sampler = None
        return pairs

    def world(self, start, goal) -> GridWorld:
        occ = self.grid.occupancy
        return InflatedWorld(occ, start, goal, self.raw, self.radius) if self.radius else GridWorld(occ, start, goal)

    def runnable(self, scenarios: Sequence[Scenario]) -> list[Scenario]:
        """The scenarios whose start and goal stay free and connected on the inflated grid."""
        if not self.radius:
            return list(scenarios)
        keep = [s for s in scenarios if self.sampler.reaches(s.start, s.goal)]
        self.sampler = None  # as after :meth:`draw`
        return keep


def iter_map_episodes(policy: Policy, gmap: GridMap, config: EvalConfig = EvalConfig(), *, worlds: int | None = None,
                      scenarios: Sequence[Scenario] | None = None, seed: int = 0, budget: int = MAP_EVAL_BUDGET,
                      executor=None, progress: Callable[[int, int], None] | None = None,
                      agent_radius: float = 0.0) -> Iterator[MapChunk]:
    """The episodes of ``policy`` on ``gmap``, one :class:`MapChunk` of :func:`map_chunk` worlds
    at a time: ``worlds`` starts and goals drawn on the map (world i by ``eval_rng(seed, i)``,
    connected under ``config.expert_rule``; the map's free cells and components are found once)
    or one episode per scenario. A chunk's worlds and tables are built when it runs and dropped
    before the next one is (hold no chunk across iterations to keep only one in memory).
    ``executor``: each chunk runs elsewhere in sub-chunks (:func:`gridnav.evaluate.run_episodes`).
    ``agent_radius`` (cells, up to gridnav.inflation.MAX_RADIUS; 0: a point): the worlds are
    the map inflated by it, and only the scenarios that stay reachable on it run (see
    :func:`evaluate_map`, which counts the others)."""
    _check_request(gmap, worlds, scenarios)
    if not isinstance(config, EvalConfig):
        raise ConfigError("config", type(config).__name__, "a gridnav.evaluate.EvalConfig")
    made = MapWorlds(gmap, config.expert_rule, agent_radius, scenarios is None)
    if scenarios is not None:
        scenarios = made.runnable(scenarios)
    pairs = made.draw(worlds, seed) if scenarios is None else None
    n = worlds if scenarios is None else len(scenarios)
    chunk = max(1, min(n, map_chunk(gmap.height, gmap.width, budget)))
    for lo in range(0, n, chunk):
        hi = min(lo + chunk, n)
        if scenarios is None:
            scens = None
            ws = [made.world((int(p[0]), int(p[1])), (int(p[2]), int(p[3]))) for p in pairs[lo:hi]]
        else:
            scens = list(scenarios[lo:hi])
            ws = [made.world(s.start, s.goal) for s in scens]
        step = None if progress is None else (lambda d, _n, lo=lo: progress(lo + d, n))
        episodes = run_episodes(policy, ws, config, progress=step, seed=seed, executor=executor, first_index=lo)
        del ws
        yield MapChunk(lo, episodes, scens)
        del episodes, scens
        check_interrupt()


def evaluate_map(policy: Policy, gmap: GridMap, config: EvalConfig = EvalConfig(), *, worlds: int | None = None,
                 scenarios: Sequence[Scenario] | None = None, seed: int = 0, budget: int = MAP_EVAL_BUDGET,
                 executor=None, progress: Callable[[int, int], None] | None = None,
                 rows: Callable[[dict], None] | None = None, agent_radius: float = 0.0) -> MapResult:
    """Summary metrics of ``policy`` on ``gmap`` (the episodes of :func:`iter_map_episodes`,
    with ``config.trace`` off), keeping 9 numbers an episode and no Episode; ``rows``, if given,
    is called with each chunk's :meth:`MapChunk.rows` as it finishes. With scenarios, the
    reference check of gridnav's optimal lengths against theirs (for a point: not with
    ``agent_radius``, which counts the scenarios the inflated map makes unreachable instead,
    :attr:`MapResult.unreachable`)."""
    table: dict[str, list] = {}
    reference = None if scenarios is None or agent_radius else ReferenceCheck()  # the file's lengths are a point's
    chunks = iter_map_episodes(policy, gmap, replace(config, trace=False) if isinstance(config, EvalConfig) else config,
                               worlds=worlds, scenarios=scenarios, seed=seed, budget=budget, executor=executor,
                               progress=progress, agent_radius=agent_radius)
    chunk = 0
    for part in chunks:
        chunk = max(chunk, len(part.episodes))
        for k, v in part.table().items():
            table.setdefault(k, []).append(v)
        if reference is not None:
            reference.add(part.episodes, part.scenarios)
        if rows is not None:
            rows(part.rows())
        del part  # the next chunk runs without this one
    ran = sum(len(v) for v in table.get("success", []))
    if not ran:
        raise MapError(f"map: {gmap.path.name!r}: no scenario stays reachable for an agent of radius "
                       f"{agent_radius:g} cells (the map inflated by it cuts off every start or goal)")
    t = {k: np.concatenate(v) for k, v in table.items()}
    unreachable = 0 if scenarios is None else len(scenarios) - ran
    return MapResult(summarize_table(t, seed=seed), chunk, reference, unreachable)


class _RowWriter:
    """Rows appended to an open file chunk by chunk: CSV (one header, then the rows) or Parquet
    (one row group a chunk)."""

    def __init__(self, path: Path, parquet: bool):
        self.path, self.parquet = path, parquet
        self._writer = None
        self._fh = None if parquet else open(path, "w", newline="")
        self._header = True

    def write(self, rows: dict) -> None:
        import pandas as pd

        frame = pd.DataFrame(rows)
        if not self.parquet:
            frame.to_csv(self._fh, index=False, header=self._header)
            self._header = False
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(frame, preserve_index=False)
        if self._writer is None:
            self._writer = pq.ParquetWriter(self.path, table.schema)
        self._writer.write_table(table)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
        if self._writer is not None:
            self._writer.close()


@contextmanager
def episode_rows_file(path):
    """A function that appends a chunk's rows (:meth:`MapChunk.rows`) to ``path``, ``.csv`` or
    ``.parquet`` by its suffix, through a temporary renamed onto ``path`` when the block ends
    without an error (on an error or an interrupt nothing is left at ``path``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise ConfigError("path", str(path), "a .csv or .parquet file")
    with AtomicFile(path, path.suffix) as tmp:
        writer = _RowWriter(tmp, suffix == ".parquet")
        try:
            yield writer.write
        finally:
            writer.close()
