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

This module is the entry point (config, result, the run over a source); the parts live beside it:
:mod:`.fidelity_samples` (labelled runs, sensor sample sets, agreement statistics),
:mod:`.fidelity_dynamics` (the expert's replays and the dynamic body's figures),
:mod:`.fidelity_loop` (policies trained on the grid, closed loop on grid / physics / physics+noise)
and :mod:`.fidelity_output` (report.md, CSVs, JSON, plots).

Library code: nothing prints; progress goes through an optional ``progress(done, total)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable

import numpy as np
import pandas as pd

from gridnav.dataset import DatasetConfig, dataset_config, generate_dataset
from gridnav.directions import STEP_LENGTH
from gridnav.errors import ConfigError, NoPathError
from gridnav.sensors import grid_sensors
from gridnav.streams import ACTUATION_STREAM
from gridnav.world import GridWorld

from physics.config import PhysicsConfig
from physics.replay import expert_replay, replay_path
from physics.world import PhysicsWorld

from .fidelity_loop import ClosedLoopConfig, closed_loop_study
from .fidelity_dynamics import DynamicsRecord, ExpertCounts, label_changes, score_replay
from .fidelity_output import confusion_table, figures_table, markdown_report, write_report
from .fidelity_samples import (
    CAUSES, KINDS, RULES, SAMPLE_SETS, Episode, SampleSet, agreement_stats, cause_counts, confusion_matrix,
    dataset_episodes, sample_points, world_episode,
)

__all__ = ["FidelityConfig", "FidelityResult", "compute_fidelity", "run_fidelity", "fidelity_report", "write_report",
           "dataset_episodes", "world_episode", "source_episodes", "Episode", "markdown_report", "figures_table",
           "confusion_table", "ClosedLoopConfig", "RULES", "SAMPLE_SETS", "KINDS", "CAUSES"]

ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class FidelityConfig:
    """What the report measures. Validated on construction (ConfigError names the field)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """The agent, controller and sensors of every physics world."""
    samples_per_move: int = 1
    """Points drawn (without replacement) among the interior sub-step centres of every arrived
    move of both replays, for the ``trajectory`` set (>= 0)."""
    seed: int = 0
    """Seed of the Generator that draws the trajectory samples and the sensor noise (the actuation
    noise, when the physics config asks for it, comes from a stream spawned from it)."""
    max_reading: int = 10
    """Confusion matrices lump readings >= this value into one last row/column (>= 1)."""
    closed_loop: ClosedLoopConfig | None = None
    """The closed-loop table (policies trained on the grid, run on the grid, in physics and in
    physics with noise; see :mod:`.fidelity_loop`); None: not run."""

    def __post_init__(self):
        if not isinstance(self.physics, PhysicsConfig):
            raise ConfigError("physics", type(self.physics).__name__, "a physics.PhysicsConfig")
        if self.closed_loop is not None and not isinstance(self.closed_loop, ClosedLoopConfig):
            raise ConfigError("closed_loop", type(self.closed_loop).__name__, "a ClosedLoopConfig or None")
        for name, lo in (("samples_per_move", 0), ("seed", 0), ("max_reading", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(name, v, f"an integer >= {lo}")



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
    """Per rule: an ExpertCounts counter."""
    dynamics: dict = field(default_factory=dict)
    """Per rule: a DynamicsRecord record."""
    labels: dict = field(default_factory=dict)
    closed_loop: dict | None = None
    """:func:`.fidelity_loop.closed_loop_study`'s result, when the config asks for it."""

    def summary(self) -> dict:
        """The figures as plain JSON-able values (see the module docstring)."""
        agree = {s: agreement_stats(self.grid[s], self.physics[s]) for s in SAMPLE_SETS}
        causes = {s: cause_counts(self.cause[s]) for s in SAMPLE_SETS}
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
            "confusion": {s: {kind: confusion_matrix(self.grid[s], self.physics[s], kind, k).tolist() for kind in KINDS}
                          for s in SAMPLE_SETS},
            "expert": expert,
            "dynamics": {r: self.dynamics[r].summary() for r in RULES if r in self.dynamics},
            "labels": dict(self.labels),
            "closed_loop": self.closed_loop,
        }



def compute_fidelity(episodes: Iterable[Episode], config: FidelityConfig | None = None,
                     source: dict | None = None, total: int | None = None,
                     progress: ProgressFn | None = None) -> FidelityResult:
    """Drive every episode through its physics world and collect the figures."""
    config = FidelityConfig() if config is None else config
    pcfg = config.physics
    rng = np.random.Generator(np.random.PCG64(config.seed))
    samples = {s: SampleSet() for s in SAMPLE_SETS}
    expert = {r: ExpertCounts() for r in RULES}
    dynamics = {r: DynamicsRecord() for r in RULES}
    labels = {"rows": 0, "changed": 0, "illegal": 0, "path_rows_changed": 0, "runs": 0,
              "runs_path_changed": 0, "runs_no_path_no_corner_cut": 0}
    range_steps = np.full(8, math.inf) if pcfg.sensor_range is None else pcfg.sensor_range / STEP_LENGTH
    # actuation noise, when asked for, from its own stream (the sensor stream stays as it was)
    act_rng = (np.random.Generator(np.random.PCG64(np.random.SeedSequence(config.seed, spawn_key=(ACTUATION_STREAM,))))
               if pcfg.actuation_noise else None)
    n = 0
    for ep in episodes:
        world = ep.world
        occ = world.occupancy
        pw = PhysicsWorld(world, pcfg, rng=rng if pcfg.sensor_noise_std > 0 else None, actuation_rng=act_rng)
        rays = pw.sensor_rays(ep.cells + 0.5, exact=True)
        samples["states"].add(ep.sensors, rays, True, range_steps)

        replays = {}
        for rule in RULES:
            replays[rule] = replay_path(pw, ep.path, rule) if rule == ep.rule else expert_replay(pw, rule)
            score_replay(expert[rule], replays[rule], occ)
            dynamics[rule].add(replays[rule])
        pts = sample_points(replays.values(), config.samples_per_move, rng)
        if len(pts):
            cells = np.minimum(np.floor(pts).astype(np.int64), [world.size - 1, occ.shape[0] - 1])
            samples["trajectory"].add(grid_sensors(occ, cells), pw.sensor_rays(pts, exact=True), False, range_steps)

        free = replays["free"]
        if free.has_path:
            label_changes(labels, occ, world.goal, free.path, replays["no-corner-cut"].path)
        n += 1
        if progress is not None:
            progress(n, total if total is not None else n)
    result = FidelityResult(config, dict(source or {}), runs=n, expert=expert, dynamics=dynamics, labels=labels)
    for s in SAMPLE_SETS:
        result.grid[s], result.physics[s], result.cause[s] = samples[s].arrays()
    labels["changed_fraction"] = labels["changed"] / labels["rows"] if labels["rows"] else float("nan")
    return result



# ----------------------------------------------------------------------------- sources

def source_episodes(source):
    """(episodes iterator, total, description) for a DatasetConfig, a dataset DataFrame, a
    (DataFrame, DatasetConfig) pair (a map dataset with its map attached:
    :func:`gridnav.dataset.with_map`) or a GridWorld (its ``free`` A* path is the labelled run)."""
    if isinstance(source, GridWorld):
        try:
            ep = world_episode(source, "free")
        except NoPathError:
            raise NoPathError("map: no path from S to G under the free diagonal rule") from None
        return iter([ep]), 1, {"kind": "map", "size": [int(source.occupancy.shape[1]), int(source.occupancy.shape[0])]}
    if isinstance(source, DatasetConfig):
        df = generate_dataset(source)
        return dataset_episodes(df, source), source.runs, {"kind": "dataset", "config": source.to_dict()}
    if isinstance(source, tuple):  # a dataset with its config (a map dataset's, its map attached)
        source, cfg = source
        runs = int(source["run_id"].nunique())
        return dataset_episodes(source, cfg), runs, {"kind": "dataset", "config": cfg.to_dict()}
    if isinstance(source, pd.DataFrame):
        cfg = dataset_config(source)
        runs = int(source["run_id"].nunique())
        return dataset_episodes(source, cfg), runs, {"kind": "dataset", "config": cfg.to_dict() if cfg else None}
    raise ConfigError("source", type(source).__name__, "a DatasetConfig, a dataset DataFrame or a GridWorld")


def run_fidelity(source, config: FidelityConfig | None = None, progress: ProgressFn | None = None,
                 source_label: str | None = None) -> FidelityResult:
    """:func:`compute_fidelity` over ``source`` (see :func:`source_episodes`), then the
    closed-loop table when ``config.closed_loop`` asks for it (its worlds drawn like the source
    dataset's, or with the defaults for a map; seeded by ``config.seed``). Progress counts the
    runs, then the closed loop's (policy, setting) evaluations."""
    config = FidelityConfig() if config is None else config
    episodes, total, desc = source_episodes(source)
    if source_label is not None:
        desc["label"] = source_label
    cl = config.closed_loop
    extra = 0 if cl is None else (1 + len(cl.models)) * 3
    result = compute_fidelity(episodes, config, desc, total + extra, progress)
    if cl is not None:
        world = None
        if isinstance(source, DatasetConfig):
            world = source.world
        elif isinstance(source, tuple):
            world = source[1].world
        elif isinstance(source, pd.DataFrame) and dataset_config(source) is not None:
            world = dataset_config(source).world
        step = None if progress is None else (lambda done, _n: progress(result.runs + done, result.runs + extra))
        result.closed_loop = closed_loop_study(cl, config.physics, world, config.seed, step)
    return result



def fidelity_report(source, out_dir, config: FidelityConfig | None = None, json_path=None,
                    progress: ProgressFn | None = None, source_label: str | None = None):
    """Compute the report over ``source`` and write it; returns (summary dict, paths)."""
    result = run_fidelity(source, config, progress, source_label)
    summary = result.summary()
    return summary, write_report(result, out_dir, json_path, summary)
