"""The grid-vs-physics fidelity report.

How far do the grid's idealised sensors and moves differ from a round robot with real range
sensors? Over every labelled state of a dataset (cell centres) and over points sampled along
the physics trajectories between cell centres, each of the 8 physics readings is compared with
the grid reading of the cell the point lies in:

- exact agreement rate (``physics == grid``, float equality) and mean absolute difference, per
  direction and per kind (axis: N, E, S, W; diagonal: NE, SE, SW, NW);
- the reading confusion (grid reading vs physics reading rounded to the nearest integer);
- the cause of each disagreement, the first that applies of: ``corner graze`` (at a cell
  centre, a diagonal line ray touches the corner of a blocked off-diagonal cell before the
  grid's first blocked cell), ``off-centre`` (the point is not a cell centre and the line ray's
  geometry differs), ``range`` (the physics sensor's range cuts the ray short),
  ``ray thickness`` (the swept circle of ``ray_radius`` touches something earlier), ``noise``
  (the Gaussian noise alone moved the reading), ``other`` (an axis ray at a cell centre whose
  geometry differs: never expected, a self-check);
- the expert in physics: the collision-free completion rate of the A* path of each diagonal rule
  replayed through :meth:`PhysicsWorld.step`, with each failure classified (a ``free``-only
  squeeze, or unexpected);
- the dynamics of those replays (the agent is a dynamic pymunk body): simulated time per
  arrived move (axis and diagonal), overshoot past the target and settling error at arrival
  (world units), contacts per episode, and the expert's success and SPL (success x optimal
  length / max(travelled length, optimal length), the travelled length being the continuous
  trajectory's) under each diagonal rule;
- labels: how many labelled states of the ``free`` expert carry a move that is not optimal for
  an expert that respects the physics (``no-corner-cut``), how many of those moves are illegal
  squeezes, and how many runs' paths change.

Library code: nothing prints; progress goes through an optional ``progress(done, total)``.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
import pandas as pd

from gridnav.dataset import DatasetConfig, dataset_config, generate_dataset, rebuild_world
from gridnav.directions import IS_DIAGONAL, NAMES, STEP_LENGTH
from gridnav.errors import ConfigError, DatasetError, NoPathError
from gridnav.expert import astar, optimal_moves
from gridnav.files import AtomicFile, jsonable
from gridnav.sensors import grid_sensors
from gridnav.world import GridWorld

from physics.config import PhysicsConfig
from physics.replay import Replay, expert_replay, is_squeeze, path_actions, replay_path
from physics.world import PhysicsWorld

ProgressFn = Callable[[int, int], None]
RULES = ("free", "no-corner-cut")
SAMPLE_SETS = ("states", "trajectory")
"""``states``: the labelled states (cell centres); ``trajectory``: points sampled along the
physics trajectories between cell centres."""
KINDS = ("axis", "diagonal")
CAUSES = ("corner graze", "off-centre", "range", "ray thickness", "noise", "other")
_AGREE = -1


@dataclass(frozen=True)
class FidelityConfig:
    """What the report measures. Validated on construction (ConfigError names the field)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """The agent, controller and sensors of every physics world."""
    samples_per_move: int = 1
    """Points drawn (without replacement) among the interior sub-step centres of every arrived
    move of both replays, for the ``trajectory`` set (>= 0)."""
    seed: int = 0
    """Seed of the one Generator that draws the trajectory samples and the sensor noise."""
    max_reading: int = 10
    """Confusion matrices lump readings >= this value into one last row/column (>= 1)."""

    def __post_init__(self):
        if not isinstance(self.physics, PhysicsConfig):
            raise ConfigError("physics", type(self.physics).__name__, "a physics.PhysicsConfig")
        for name, lo in (("samples_per_move", 0), ("seed", 0), ("max_reading", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(name, v, f"an integer >= {lo}")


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


# ----------------------------------------------------------------------------- collection

class _Samples:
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


@dataclass
class _Expert:
    episodes: int = 0
    completed: int = 0
    no_path: int = 0
    moves: int = 0
    collisions: int = 0
    timeouts: int = 0
    squeeze_collisions: int = 0
    unexpected: int = 0
    """Failures that are not squeezes, plus squeezes that arrived."""


@dataclass
class _Dynamics:
    """What the dynamic body did over the expert replays of one rule."""

    move_time: dict = field(default_factory=lambda: {k: [] for k in KINDS})
    overshoot: list = field(default_factory=list)
    settle_error: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    completed: list = field(default_factory=list)
    spl: list = field(default_factory=list)

    def add(self, rep: Replay) -> None:
        if not rep.has_path:
            return
        for o, a in zip(rep.outcomes, path_actions(rep.path)):
            if o.status == "arrived":
                self.move_time["diagonal" if IS_DIAGONAL[a] else "axis"].append(o.sim_time)
                self.overshoot.append(getattr(o, "overshoot", 0.0))
                self.settle_error.append(getattr(o, "settle_error", 0.0))
        self.contacts.append(rep.contacts)
        self.completed.append(rep.completed)
        self.spl.append(rep.spl)

    def summary(self) -> dict:
        def mean(v):
            return float(np.mean(v)) if len(v) else float("nan")

        def top(v):
            return float(np.max(v)) if len(v) else float("nan")

        return {"episodes": len(self.spl), "success": mean(self.completed), "spl": mean(self.spl),
                "moves_arrived": sum(len(v) for v in self.move_time.values()),
                "time_per_move_axis": mean(self.move_time["axis"]),
                "time_per_move_diagonal": mean(self.move_time["diagonal"]),
                "overshoot_mean": mean(self.overshoot), "overshoot_max": top(self.overshoot),
                "settle_error_mean": mean(self.settle_error), "settle_error_max": top(self.settle_error),
                "contacts_per_episode": mean(self.contacts)}


@dataclass
class FidelityResult:
    """Everything the report is drawn from (arrays per sample set, counters)."""

    config: FidelityConfig
    source: dict
    runs: int = 0
    grid: dict = field(default_factory=dict)
    """Per sample set: (M, 8) grid readings."""
    physics: dict = field(default_factory=dict)
    """Per sample set: (M, 8) physics readings."""
    cause: dict = field(default_factory=dict)
    """Per sample set: (M, 8) int8 cause index into CAUSES, -1 where the readings agree."""
    expert: dict = field(default_factory=dict)
    """Per rule: an _Expert counter."""
    dynamics: dict = field(default_factory=dict)
    """Per rule: a _Dynamics record."""
    labels: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The figures as plain JSON-able values (see the module docstring)."""
        agree = {s: _agreement(self.grid[s], self.physics[s]) for s in SAMPLE_SETS}
        causes = {s: _causes(self.cause[s]) for s in SAMPLE_SETS}
        expert = {r: asdict(self.expert[r]) for r in RULES}
        completion = {r: (e["completed"] / e["episodes"] if e["episodes"] else float("nan")) for r, e in expert.items()}
        k = self.config.max_reading
        return {
            "source": self.source,
            "runs": self.runs,
            "states": int(len(self.grid["states"])),
            "trajectory_samples": int(len(self.grid["trajectory"])),
            "physics": self.config.physics.to_dict(),
            "samples_per_move": self.config.samples_per_move,
            "seed": self.config.seed,
            "axis_agreement": agree["states"]["axis"]["agreement"],
            "diagonal_agreement": agree["states"]["diagonal"]["agreement"],
            "trajectory_axis_agreement": agree["trajectory"]["axis"]["agreement"],
            "trajectory_diagonal_agreement": agree["trajectory"]["diagonal"]["agreement"],
            "expert_completion": completion,
            "labels_changed": self.labels["changed"],
            "agreement": agree,
            "causes": causes,
            "confusion": {s: {kind: _confusion(self.grid[s], self.physics[s], kind, k).tolist() for kind in KINDS}
                          for s in SAMPLE_SETS},
            "expert": expert,
            "dynamics": {r: self.dynamics[r].summary() for r in RULES if r in self.dynamics},
            "labels": dict(self.labels),
        }


def _kind_mask(kind: str) -> np.ndarray:
    return IS_DIAGONAL if kind == "diagonal" else ~IS_DIAGONAL


def _stats(g: np.ndarray, p: np.ndarray) -> dict:
    n = int(g.size)
    if n == 0:
        return {"n": 0, "agreement": float("nan"), "rounded_agreement": float("nan"),
                "mean_abs_diff": float("nan"), "mean_diff": float("nan")}
    d = p - g
    return {"n": n, "agreement": float(np.mean(p == g)), "rounded_agreement": float(np.mean(np.rint(p) == g)),
            "mean_abs_diff": float(np.mean(np.abs(d))), "mean_diff": float(np.mean(d))}


def _agreement(g: np.ndarray, p: np.ndarray) -> dict:
    out = {kind: _stats(g[:, _kind_mask(kind)], p[:, _kind_mask(kind)]) for kind in KINDS}
    out["all"] = _stats(g, p)
    for i, name in enumerate(NAMES):
        out[name] = _stats(g[:, i], p[:, i])
    return out


def _causes(cause: np.ndarray) -> dict:
    out = {}
    for kind in KINDS:
        c = cause[:, _kind_mask(kind)]
        out[kind] = {name: int(np.sum(c == j)) for j, name in enumerate(CAUSES)}
    return out


def _confusion(g: np.ndarray, p: np.ndarray, kind: str, k: int) -> np.ndarray:
    m = _kind_mask(kind)
    gi = np.minimum(g[:, m].astype(np.int64).ravel(), k)
    pi = np.clip(np.rint(p[:, m]).astype(np.int64).ravel(), 0, k)
    out = np.zeros((k + 1, k + 1), dtype=np.int64)
    np.add.at(out, (gi, pi), 1)
    return out


def _sample_points(replays: Iterable[Replay], per_move: int, rng: np.random.Generator) -> np.ndarray:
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


def _score_replay(stats: _Expert, rep: Replay, occ) -> None:
    if not rep.has_path:
        stats.no_path += 1
        return
    stats.episodes += 1
    stats.completed += rep.completed
    stats.moves += len(rep.outcomes)
    path = rep.path
    for k, out in enumerate(rep.outcomes):
        a = path_actions(path[k:k + 2])[0]
        squeeze = is_squeeze(occ, path[k], a)
        if out.status == "arrived":
            stats.unexpected += squeeze
            continue
        stats.collisions += out.status == "collision"
        stats.timeouts += out.status == "timeout"
        if out.status == "collision" and squeeze:
            stats.squeeze_collisions += 1
        else:
            stats.unexpected += 1


def compute_fidelity(episodes: Iterable[Episode], config: FidelityConfig | None = None,
                     source: dict | None = None, total: int | None = None,
                     progress: ProgressFn | None = None) -> FidelityResult:
    """Drive every episode through its physics world and collect the figures."""
    config = FidelityConfig() if config is None else config
    pcfg = config.physics
    rng = np.random.Generator(np.random.PCG64(config.seed))
    samples = {s: _Samples() for s in SAMPLE_SETS}
    expert = {r: _Expert() for r in RULES}
    dynamics = {r: _Dynamics() for r in RULES}
    labels = {"rows": 0, "changed": 0, "illegal": 0, "path_rows_changed": 0, "runs": 0,
              "runs_path_changed": 0, "runs_no_path_no_corner_cut": 0}
    range_steps = np.full(8, math.inf) if pcfg.sensor_range is None else pcfg.sensor_range / STEP_LENGTH
    n = 0
    for ep in episodes:
        world = ep.world
        occ = world.occupancy
        pw = PhysicsWorld(world, pcfg, rng=rng if pcfg.sensor_noise_std > 0 else None)
        rays = pw.sensor_rays(ep.cells + 0.5, exact=True)
        samples["states"].add(ep.sensors, rays, True, range_steps)

        replays = {}
        for rule in RULES:
            replays[rule] = replay_path(pw, ep.path, rule) if rule == ep.rule else expert_replay(pw, rule)
            _score_replay(expert[rule], replays[rule], occ)
            dynamics[rule].add(replays[rule])
        pts = _sample_points(replays.values(), config.samples_per_move, rng)
        if len(pts):
            cells = np.minimum(np.floor(pts).astype(np.int64), [world.size - 1, occ.shape[0] - 1])
            samples["trajectory"].add(grid_sensors(occ, cells), pw.sensor_rays(pts, exact=True), False, range_steps)

        free = replays["free"]
        if free.has_path:
            _label_changes(labels, occ, world.goal, free.path, replays["no-corner-cut"].path)
        n += 1
        if progress is not None:
            progress(n, total if total is not None else n)
    result = FidelityResult(config, dict(source or {}), runs=n, expert=expert, dynamics=dynamics, labels=labels)
    for s in SAMPLE_SETS:
        result.grid[s], result.physics[s], result.cause[s] = samples[s].arrays()
    labels["changed_fraction"] = labels["changed"] / labels["rows"] if labels["rows"] else float("nan")
    return result


def _label_changes(labels: dict, occ, goal, free_path, nc_path) -> None:
    actions = path_actions(free_path)
    labels["runs"] += 1
    labels["rows"] += len(actions)
    if nc_path is None:
        labels["runs_no_path_no_corner_cut"] += 1
        mask = np.zeros(occ.shape, dtype=np.uint8)
    else:
        mask = optimal_moves(occ, goal, "no-corner-cut")
    nc_pairs = set()
    if nc_path is not None:
        nc_pairs = set(zip(nc_path[:-1], path_actions(nc_path)))
        labels["runs_path_changed"] += tuple(free_path) != tuple(nc_path)
    else:
        labels["runs_path_changed"] += 1
    for cell, a in zip(free_path[:-1], actions):
        x, y = cell
        labels["changed"] += not (int(mask[y, x]) >> a & 1)
        labels["illegal"] += is_squeeze(occ, cell, a)
        labels["path_rows_changed"] += (cell, a) not in nc_pairs


# ----------------------------------------------------------------------------- sources

def source_episodes(source):
    """(episodes iterator, total, description) for a DatasetConfig, a dataset DataFrame or a
    GridWorld (its ``free`` A* path is the labelled run)."""
    if isinstance(source, GridWorld):
        try:
            ep = world_episode(source, "free")
        except NoPathError:
            raise NoPathError("map: no path from S to G under the free diagonal rule") from None
        return iter([ep]), 1, {"kind": "map", "size": [int(source.occupancy.shape[1]), int(source.occupancy.shape[0])]}
    if isinstance(source, DatasetConfig):
        df = generate_dataset(source)
        return dataset_episodes(df, source), source.runs, {"kind": "dataset", "config": source.to_dict()}
    if isinstance(source, pd.DataFrame):
        cfg = dataset_config(source)
        runs = int(source["run_id"].nunique())
        return dataset_episodes(source, cfg), runs, {"kind": "dataset", "config": cfg.to_dict() if cfg else None}
    raise ConfigError("source", type(source).__name__, "a DatasetConfig, a dataset DataFrame or a GridWorld")


def run_fidelity(source, config: FidelityConfig | None = None, progress: ProgressFn | None = None,
                 source_label: str | None = None) -> FidelityResult:
    """:func:`compute_fidelity` over ``source`` (see :func:`source_episodes`)."""
    episodes, total, desc = source_episodes(source)
    if source_label is not None:
        desc["label"] = source_label
    return compute_fidelity(episodes, config, desc, total, progress)


# ----------------------------------------------------------------------------- outputs

def figures_table(summary: dict) -> pd.DataFrame:
    """The figures as a long table: section, samples, group, metric, value."""
    rows = []
    for s in SAMPLE_SETS:
        for group, st in summary["agreement"][s].items():
            for metric in ("n", "agreement", "rounded_agreement", "mean_abs_diff", "mean_diff"):
                rows.append(("sensor", s, group, metric, st[metric]))
        for kind in KINDS:
            for cause, count in summary["causes"][s][kind].items():
                rows.append(("cause", s, kind, cause, count))
    for rule in RULES:
        rows.append(("expert", "", rule, "completion", summary["expert_completion"][rule]))
        for metric, v in summary["expert"][rule].items():
            rows.append(("expert", "", rule, metric, v))
    for rule, d in summary.get("dynamics", {}).items():
        for metric, v in d.items():
            rows.append(("dynamics", "", rule, metric, v))
    for metric, v in summary["labels"].items():
        rows.append(("labels", "", "free vs no-corner-cut", metric, v))
    df = pd.DataFrame(rows, columns=["section", "samples", "group", "metric", "value"])
    df["value"] = pd.Series([r[4] for r in rows], dtype=object)  # counts stay integers in the CSV
    return df


def confusion_table(summary: dict) -> pd.DataFrame:
    """Long table of the confusion counts: samples, kind, grid_reading, physics_reading, count
    (the last reading stands for '>= max_reading')."""
    rows = []
    for s in SAMPLE_SETS:
        for kind in KINDS:
            m = np.asarray(summary["confusion"][s][kind])
            for gi in range(m.shape[0]):
                for pi in range(m.shape[1]):
                    if m[gi, pi]:
                        rows.append((s, kind, gi, pi, int(m[gi, pi])))
    return pd.DataFrame(rows, columns=["samples", "kind", "grid_reading", "physics_reading", "count"])


def _pct(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}%"


def markdown_report(summary: dict) -> str:
    """The report as markdown."""
    src = summary["source"]
    p = summary["physics"]
    lines = ["# Grid vs physics fidelity", ""]
    what = src.get("label") or src.get("kind", "?")
    lines.append(f"Source: {what}; {summary['runs']} runs, {summary['states']} labelled states, "
                 f"{summary['trajectory_samples']} trajectory samples ({summary['samples_per_move']} per arrived move), "
                 f"seed {summary['seed']}.")
    lines.append(f"Physics: agent radius {p['agent_radius']:g}, dt {p['dt']:g} s x {p['substeps']} sub-steps, "
                 f"speed {p['max_speed']:g} cells/s, sensor range "
                 f"{'unlimited' if p['sensor_range'] is None else format(p['sensor_range'], 'g')}, "
                 f"ray radius {p['ray_radius']:g}, noise std {p['sensor_noise_std']:g}.")
    lines += ["", "## Headline", "", "| | axis rays | diagonal rays |", "| --- | --- | --- |",
              f"| exact agreement at labelled states | {_pct(summary['axis_agreement'])} | {_pct(summary['diagonal_agreement'])} |",
              f"| exact agreement along trajectories | {_pct(summary['trajectory_axis_agreement'])} | "
              f"{_pct(summary['trajectory_diagonal_agreement'])} |", ""]
    ec = summary["expert_completion"]
    lab = summary["labels"]
    lines += [f"Expert collision-free completion in physics: free {_pct(ec['free'])}, "
              f"no-corner-cut {_pct(ec['no-corner-cut'])}.",
              f"Labels of the free expert that are not optimal under no-corner-cut: {lab['changed']} of "
              f"{lab['rows']} ({_pct(lab['changed_fraction'])}); {lab['illegal']} of them are squeezes that collide.",
              ""]
    for s in SAMPLE_SETS:
        title = "labelled states (cell centres)" if s == "states" else "trajectory samples (between centres)"
        lines += [f"## Sensors at {title}", "",
                  "| direction | n | exact agreement | agreement after rounding | mean abs diff | mean diff (physics - grid) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for group in (*NAMES, "axis", "diagonal", "all"):
            st = summary["agreement"][s][group]
            lines.append(f"| {group} | {st['n']} | {_pct(st['agreement'])} | {_pct(st['rounded_agreement'])} | "
                         f"{st['mean_abs_diff']:.4f} | {st['mean_diff']:+.4f} |")
        lines.append("")
    lines += ["## Causes of disagreement", "", "| samples | kind | " + " | ".join(CAUSES) + " |",
              "|" + " --- |" * (2 + len(CAUSES))]
    for s in SAMPLE_SETS:
        for kind in KINDS:
            c = summary["causes"][s][kind]
            lines.append(f"| {s} | {kind} | " + " | ".join(str(c[x]) for x in CAUSES) + " |")
    k = len(summary["confusion"]["states"]["diagonal"]) - 1
    lines += ["", f"## Reading confusion, diagonal rays at labelled states (rows grid, columns physics; {k} = '>= {k}')", "",
              "| grid \\ physics | " + " | ".join(str(j) for j in range(k + 1)) + " |", "|" + " --- |" * (k + 2)]
    for gi, row in enumerate(summary["confusion"]["states"]["diagonal"]):
        lines.append(f"| {gi} | " + " | ".join(str(v) for v in row) + " |")
    lines += ["", "## The expert in physics", "",
              "| rule | episodes | completed | completion | no path | moves | collisions | squeeze collisions | timeouts | unexpected |",
              "|" + " --- |" * 10]
    for rule in RULES:
        e = summary["expert"][rule]
        lines.append(f"| {rule} | {e['episodes']} | {e['completed']} | {_pct(ec[rule])} | {e['no_path']} | {e['moves']} | "
                     f"{e['collisions']} | {e['squeeze_collisions']} | {e['timeouts']} | {e['unexpected']} |")
    lines += ["", "Completion = episodes whose every move arrived / episodes with a path under the rule. A replay "
              "stops at its first failed move. 'unexpected' counts failures that are not squeezes plus squeezes "
              "that arrived (0 when the physics matches the no-corner-cut rule).", ""]
    dyn = summary.get("dynamics", {})
    if dyn:
        lines += ["## Dynamics of the expert in physics", "",
                  f"The agent is a dynamic body (mass {p.get('mass', float('nan')):g}, max acceleration "
                  f"{p.get('max_accel', float('nan')):g} cells/s^2); a move arrives when it settles within "
                  f"{p.get('settle_tolerance', float('nan')):g} cells of the target centre.", "",
                  "| rule | episodes | success | SPL | s per axis move | s per diagonal move | overshoot mean / max | "
                  "settling error mean / max | contacts per episode |", "|" + " --- |" * 9]
        for rule in RULES:
            d = dyn[rule]
            lines.append(f"| {rule} | {d['episodes']} | {_pct(d['success'])} | {d['spl']:.4f} | "
                         f"{d['time_per_move_axis']:.3f} | {d['time_per_move_diagonal']:.3f} | "
                         f"{d['overshoot_mean']:.4f} / {d['overshoot_max']:.4f} | "
                         f"{d['settle_error_mean']:.4f} / {d['settle_error_max']:.4f} | {d['contacts_per_episode']:.3f} |")
        lines += ["", "SPL = success x optimal length / max(travelled, optimal), travelled along the continuous "
                  "trajectory (the returns after a collision included). Overshoot and settling error are in cells, "
                  "over arrived moves; times in simulated seconds.", ""]
    lines += [
              "## Labels: free vs no-corner-cut", "",
              "| figure | value |", "| --- | --- |",
              f"| labelled states of the free expert | {lab['rows']} |",
              f"| label not optimal under no-corner-cut | {lab['changed']} ({_pct(lab['changed_fraction'])}) |",
              f"| label is a squeeze (collides in physics) | {lab['illegal']} |",
              f"| (cell, move) of the free path absent from the no-corner-cut path | {lab['path_rows_changed']} |",
              f"| runs whose no-corner-cut path differs | {lab['runs_path_changed']} of {lab['runs']} |",
              f"| runs with no no-corner-cut path | {lab['runs_no_path_no_corner_cut']} |",
              "", "## Files", "",
              "`figures.csv` (every figure above, long format), `confusion.csv` (all four confusion matrices), "
              "`fidelity.json`, `agreement.png`, `causes.png`, `confusion.png`, `expert.png`.", ""]
    return "\n".join(lines)


def _figures(summary: dict) -> dict[str, bytes]:
    """The PNG plots, drawn headless (matplotlib's Agg canvas, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def png(fig) -> bytes:
        FigureCanvasAgg(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return buf.getvalue()

    out = {}
    # fixed margins: constrained layout would double the drawing time
    fig = Figure(figsize=(8, 3.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.95, wspace=0.3)
    ax = fig.add_subplot(1, 2, 1)
    x = np.arange(8)
    for j, s in enumerate(SAMPLE_SETS):
        ax.bar(x + (j - 0.5) * 0.4, [summary["agreement"][s][nm]["agreement"] for nm in NAMES], 0.4, label=s)
    ax.set_xticks(x, NAMES)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("exact agreement")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    for j, s in enumerate(SAMPLE_SETS):
        ax.bar(x + (j - 0.5) * 0.4, [summary["agreement"][s][nm]["mean_abs_diff"] for nm in NAMES], 0.4, label=s)
    ax.set_xticks(x, NAMES)
    ax.set_ylabel("mean |physics - grid| (cells)")
    out["agreement.png"] = png(fig)

    fig = Figure(figsize=(8, 3.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.15, top=0.95)
    ax = fig.add_subplot(1, 1, 1)
    labels = [f"{s}\n{k}" for s in SAMPLE_SETS for k in KINDS]
    bottom = np.zeros(len(labels))
    for cause in CAUSES:
        v = np.array([summary["causes"][s][k][cause] for s in SAMPLE_SETS for k in KINDS], dtype=float)
        ax.bar(labels, v, bottom=bottom, label=cause)
        bottom += v
    ax.set_ylabel("disagreeing readings")
    ax.legend(fontsize=8)
    out["causes.png"] = png(fig)

    fig = Figure(figsize=(8, 7))
    fig.subplots_adjust(left=0.07, right=0.97, bottom=0.07, top=0.95, wspace=0.3, hspace=0.35)
    for j, (s, k) in enumerate([(s, k) for s in SAMPLE_SETS for k in KINDS]):
        ax = fig.add_subplot(2, 2, j + 1)
        m = np.asarray(summary["confusion"][s][k], dtype=float)
        im = ax.imshow(np.log10(1 + m), origin="lower", cmap="viridis")
        ax.set_title(f"{s}, {k}", fontsize=9)
        ax.set_xlabel("physics reading (rounded)")
        ax.set_ylabel("grid reading")
        fig.colorbar(im, ax=ax, label="log10(1 + count)")
    out["confusion.png"] = png(fig)

    fig = Figure(figsize=(5, 3.4))
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.1, top=0.9)
    ax = fig.add_subplot(1, 1, 1)
    rates = [summary["expert_completion"][r] for r in RULES]
    ax.bar(RULES, [0 if math.isnan(v) else v for v in rates], color=["tab:red", "tab:green"])
    for i, v in enumerate(rates):
        ax.text(i, (0 if math.isnan(v) else v) + 0.02, _pct(v), ha="center")
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("collision-free completion")
    ax.set_title("A* expert replayed in physics", fontsize=9)
    out["expert.png"] = png(fig)
    return out


def _write_atomic(path: Path, data: bytes) -> None:
    with AtomicFile(path) as tmp:
        tmp.write_bytes(data)


def write_report(result: FidelityResult, out_dir, json_path=None, summary: dict | None = None) -> list[Path]:
    """Write report.md, figures.csv, confusion.csv, fidelity.json and the PNGs into
    ``out_dir`` (and the JSON also to ``json_path``). Every file is rendered in memory first and
    written through a temporary file renamed into place. Returns the paths written."""
    out_dir = Path(out_dir)
    summary = result.summary() if summary is None else summary
    text = json.dumps(jsonable(summary), indent=2).encode()
    files = {
        "report.md": markdown_report(summary).encode(),
        "figures.csv": figures_table(summary).to_csv(index=False).encode(),
        "confusion.csv": confusion_table(summary).to_csv(index=False).encode(),
        "fidelity.json": text,
        **_figures(summary),
    }
    written = []
    for name, data in files.items():
        _write_atomic(out_dir / name, data)
        written.append(out_dir / name)
    if json_path is not None:
        _write_atomic(Path(json_path), text)
        written.append(Path(json_path))
    return written


def fidelity_report(source, out_dir, config: FidelityConfig | None = None, json_path=None,
                    progress: ProgressFn | None = None, source_label: str | None = None):
    """Compute the report over ``source`` and write it; returns (summary dict, paths)."""
    result = run_fidelity(source, config, progress, source_label)
    summary = result.summary()
    return summary, write_report(result, out_dir, json_path, summary)
