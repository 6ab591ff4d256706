"""Collection of sensor samples for the fidelity study (:mod:`gridnav.experiments.fidelity`).

The labelled runs (:class:`Episode`, from a dataset or one world), the readings of one sample set
with the cause of each disagreement (:class:`SampleSet`), the per-direction statistics drawn from
them, and the draw of trajectory points between cell centres. Readings are in grid steps (cells
along an axis ray, diagonal steps along a diagonal one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np
import pandas as pd

from gridnav.dataset import DatasetConfig, dataset_config, rebuild_world
from gridnav.directions import IS_DIAGONAL, NAMES
from gridnav.errors import DatasetError
from gridnav.expert import astar
from gridnav.sensors import grid_sensors
from gridnav.world import GridWorld

from physics.replay import Replay, path_actions

RULES = ("free", "no-corner-cut")
SAMPLE_SETS = ("states", "trajectory")
"""``states``: the labelled states (cell centres); ``trajectory``: points sampled along the
physics trajectories between cell centres."""
KINDS = ("axis", "diagonal")
CAUSES = ("corner graze", "off-centre", "range", "ray thickness", "noise", "other")
_AGREE = -1


@dataclass(frozen=True)
class Episode:
    """One labelled run: a world and the expert's states on it."""

    run_id: int
    world: GridWorld
    rule: str
    """Diagonal rule of the labelling expert."""
    cells: np.ndarray
    """(n, 2) int labelled cells (x, y), start first; the goal is not a labelled state."""
    actions: np.ndarray
    """(n,) the expert's move at each labelled cell."""
    sensors: np.ndarray
    """(n, 8) the grid readings recorded at each labelled cell."""

    @property
    def path(self) -> list[tuple[int, int]]:
        return [tuple(map(int, c)) for c in self.cells] + [tuple(self.world.goal)]


def world_episode(world: GridWorld, diagonal: str = "free", run_id: int = 0) -> Episode:
    """The A* expert's labelled states on one world (e.g. one drawn as an ASCII map)."""
    path = astar(world.occupancy, world.start, world.goal, diagonal)
    cells = np.array(path[:-1], dtype=np.int64).reshape(-1, 2)
    return Episode(run_id, world, diagonal, cells, np.array(path_actions(path), dtype=np.int64),
                   grid_sensors(world.occupancy, cells))


def dataset_episodes(df: pd.DataFrame, config: DatasetConfig | None = None) -> Iterator[Episode]:
    """The runs of a dataset frame with their rebuilt worlds (``config`` defaults to the
    frame's recorded generating config). DatasetError when a run does not match its world."""
    config = dataset_config(df) if config is None else config
    if config is None:
        raise DatasetError("data: the dataset carries no generating config (CSV?); "
                           "the fidelity report needs it to rebuild the worlds")
    df = df.sort_values("timestamp", kind="stable")
    runs = df["run_id"].to_numpy(np.int64)
    cells = df[["position_x", "position_y"]].to_numpy(np.int64)
    sensors = df[[f"sensor_{i}" for i in range(8)]].to_numpy(np.int64)
    actions = df["action"].to_numpy(np.int64)
    cuts = np.flatnonzero(np.diff(runs)) + 1
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(runs)]):
        r = int(runs[lo])
        world = rebuild_world(config, r)
        if not np.array_equal(grid_sensors(world.occupancy, cells[lo:hi]), sensors[lo:hi]):
            raise DatasetError(f"data: run {r} does not match the world rebuilt from its config")
        yield Episode(r, world, config.world.diagonal, cells[lo:hi], actions[lo:hi], sensors[lo:hi])



class SampleSet:
    """Readings of one sample set, grown episode by episode."""

    def __init__(self):
        self.grid: list[np.ndarray] = []
        self.physics: list[np.ndarray] = []
        self.cause: list[np.ndarray] = []

    def add(self, grid, rays, centre: bool, range_steps) -> None:
        g = np.asarray(grid, dtype=np.float64)
        final = rays.readings
        exact = rays.exact
        ranged = np.minimum(exact + 0.5, range_steps) - 0.5
        noiseless = rays.noiseless
        cause = np.full(g.shape, _AGREE, dtype=np.int8)
        differs = final != g
        geo = differs & (exact != g)
        if centre:
            cause[geo & IS_DIAGONAL[None, :]] = CAUSES.index("corner graze")
            cause[geo & ~IS_DIAGONAL[None, :]] = CAUSES.index("other")
        else:
            cause[geo] = CAUSES.index("off-centre")
        rest = differs & ~geo
        rng_ = rest & (ranged != g)
        cause[rng_] = CAUSES.index("range")
        rest &= ~rng_
        thick = rest & (noiseless != g)
        cause[thick] = CAUSES.index("ray thickness")
        cause[rest & ~thick] = CAUSES.index("noise")
        self.grid.append(g)
        self.physics.append(final)
        self.cause.append(cause)

    def arrays(self):
        if not self.grid:
            z = np.zeros((0, 8))
            return z, z.copy(), np.zeros((0, 8), np.int8)
        return np.vstack(self.grid), np.vstack(self.physics), np.vstack(self.cause)



def kind_mask(kind: str) -> np.ndarray:
    return IS_DIAGONAL if kind == "diagonal" else ~IS_DIAGONAL


def reading_stats(g: np.ndarray, p: np.ndarray) -> dict:
    n = int(g.size)
    if n == 0:
        return {"n": 0, "agreement": float("nan"), "rounded_agreement": float("nan"),
                "mean_abs_diff": float("nan"), "mean_diff": float("nan")}
    d = p - g
    return {"n": n, "agreement": float(np.mean(p == g)), "rounded_agreement": float(np.mean(np.rint(p) == g)),
            "mean_abs_diff": float(np.mean(np.abs(d))), "mean_diff": float(np.mean(d))}


def agreement_stats(g: np.ndarray, p: np.ndarray) -> dict:
    out = {kind: reading_stats(g[:, kind_mask(kind)], p[:, kind_mask(kind)]) for kind in KINDS}
    out["all"] = reading_stats(g, p)
    for i, name in enumerate(NAMES):
        out[name] = reading_stats(g[:, i], p[:, i])
    return out


def cause_counts(cause: np.ndarray) -> dict:
    out = {}
    for kind in KINDS:
        c = cause[:, kind_mask(kind)]
        out[kind] = {name: int(np.sum(c == j)) for j, name in enumerate(CAUSES)}
    return out


def confusion_matrix(g: np.ndarray, p: np.ndarray, kind: str, k: int) -> np.ndarray:
    m = kind_mask(kind)
    gi = np.minimum(g[:, m].astype(np.int64).ravel(), k)
    pi = np.clip(np.rint(p[:, m]).astype(np.int64).ravel(), 0, k)
    out = np.zeros((k + 1, k + 1), dtype=np.int64)
    np.add.at(out, (gi, pi), 1)
    return out


def sample_points(replays: Iterable[Replay], per_move: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``per_move`` interior sub-step centres of every arrived move, drawn without
    replacement (one uniform key per candidate point; the smallest keys of each move win)."""
    inner = [o.trajectory[1:-1] for rep in replays for o in rep.outcomes if o.status == "arrived"]
    inner = [t for t in inner if len(t)]
    if per_move == 0 or not inner:
        return np.zeros((0, 2))
    pts = np.vstack(inner)
    move = np.repeat(np.arange(len(inner)), [len(t) for t in inner])
    keys = rng.random(len(pts))
    order = np.lexsort((keys, move))
    first = np.r_[0, np.cumsum([len(t) for t in inner])[:-1]]
    rank = np.arange(len(pts)) - first[move[order]]
    return pts[np.sort(order[rank < per_move])]

