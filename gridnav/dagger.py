"""DAgger (Ross, Gordon and Bagnell 2011) and a full-coverage expert baseline.

Iteration 0 is plain behaviour cloning on the A* dataset. Iteration i >= 1 rolls out the mixture
"expert with probability beta_i, else the learner" in the training worlds, labels every visited
state with an optimal move looked up in the goal distance field, aggregates and refits. Each
iteration's learner is scored in fresh evaluation worlds (:mod:`gridnav.evaluate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pandas as pd

from .dataset import COLUMNS, DTYPES, DatasetConfig, generate_dataset, rebuild_world
from .errors import ConfigError
from .evaluate import EvalConfig, ExpertPolicy, ModelPolicy, evaluate, pick_optimal, run_episodes
from .expert import distance_field, optimal_moves
from .features import feature_matrix
from .sensors import bearing, grid_sensors


@dataclass(frozen=True)
class DaggerConfig:
    """One DAgger experiment."""

    train: DatasetConfig = field(default_factory=lambda: DatasetConfig(runs=3000))
    """Training worlds and the iteration-0 expert dataset."""
    iterations: int = 5
    """DAgger iterations after behaviour cloning."""
    beta: float = 0.5
    """Expert share of the mixture in iteration 1 (beta_i = beta * decay**(i - 1))."""
    decay: float = 0.5
    """Per-iteration factor of beta."""
    eval_worlds: int = 500
    """Fresh worlds each iteration's learner is scored on."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """How evaluation episodes run (the backend, the rules)."""
    seed: int = 0

    def __post_init__(self):
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 0:
            raise ConfigError("iterations", self.iterations, "an integer >= 0")
        for name in ("beta", "decay"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(name, getattr(self, name), "a number in [0, 1]")
        if isinstance(self.eval_worlds, bool) or not isinstance(self.eval_worlds, int) or self.eval_worlds <= 0:
            raise ConfigError("eval_worlds", self.eval_worlds, "an integer > 0")

    def beta_at(self, i: int) -> float:
        return 0.0 if i == 0 else self.beta * self.decay ** (i - 1)


class MixturePolicy:
    """The expert's move with probability beta, else the learner's; each episode has its own
    random stream."""

    def __init__(self, learner, beta: float, seed: int):
        self.learner, self.beta, self.seed = learner, beta, seed
        self.expert = ExpertPolicy()
        self.name = f"mixture({beta:g})"

    def reset(self, worlds, diagonal):
        self.expert.reset(worlds, diagonal)
        self.learner.reset(worlds, diagonal)
        self._rngs = [np.random.default_rng([self.seed, i]) for i in range(len(worlds))]

    def act(self, obs, episodes):
        mine = self.learner.act(obs, episodes)
        if self.beta == 0.0:
            return mine
        theirs = self.expert.act(obs, episodes)
        use = np.array([self._rngs[e].random() < self.beta for e in episodes])
        return np.where(use, theirs, mine)


def label_rows(world, run_id: int, cells, sensors, rule: str) -> pd.DataFrame:
    """Dataset rows for the states (cells, with the readings seen there) of one world, labelled
    by the distance field: optimal_actions is every optimal move, action the one closest in
    bearing to the goal. States that cannot reach the goal, and the goal itself, are dropped."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    masks = optimal_moves(world.occupancy, world.goal, rule, distance_field(world.occupancy, world.goal, rule))
    m = masks[cells[:, 1], cells[:, 0]]
    keep = m > 0
    cells, m, sens = cells[keep], m[keep], np.asarray(sensors, dtype=np.float64).reshape(-1, 8)[keep]
    dx = (world.goal[0] - cells[:, 0]).astype(np.float64)
    dy = (world.goal[1] - cells[:, 1]).astype(np.float64)
    direction = bearing(dx, dy)
    cols = {"timestamp": np.zeros(len(cells), np.int64), "run_id": np.full(len(cells), run_id),
            "position_x": cells[:, 0], "position_y": cells[:, 1],
            **{f"sensor_{i}": np.rint(sens[:, i]) for i in range(8)},
            "distance_to_goal": np.hypot(dx, dy), "goal_direction": direction,
            "action": [pick_optimal(int(a), d) for a, d in zip(m, direction)], "optimal_actions": m}
    return pd.DataFrame({c: np.asarray(cols[c]).astype(DTYPES[c]) for c in COLUMNS})


def full_coverage_dataset(config: DatasetConfig) -> pd.DataFrame:
    """Every free cell of every training world that can reach the goal, labelled by the expert."""
    frames = []
    for r in range(config.runs):
        w = rebuild_world(config, r)
        ys, xs = np.nonzero(~w.occupancy)
        cells = np.column_stack([xs, ys])
        frames.append(label_rows(w, r, cells, grid_sensors(w.occupancy, cells), config.world.diagonal))
    df = pd.concat(frames, ignore_index=True)
    df["timestamp"] = np.arange(len(df))
    return df


@dataclass
class Iteration:
    iteration: int
    beta: float
    rows: int
    """Training rows after aggregation."""
    summary: dict
    """Evaluation metrics of this iteration's learner."""
    model: object = None


def fit(make_model: Callable[[], object], features: str, df: pd.DataFrame):
    """A fresh estimator from ``make_model`` fitted on ``df``'s feature set ``features``."""
    from .models import fit_model

    return fit_model(make_model(), feature_matrix(df, features), df["action"].to_numpy())


def dagger(make_model: Callable[[], object], features: str, config: DaggerConfig = DaggerConfig(),
           on_iteration: Callable[[Iteration], None] | None = None) -> list[Iteration]:
    """Run behaviour cloning then ``config.iterations`` DAgger iterations; returns them all."""
    train = config.train
    rule = config.eval.expert_rule
    data = generate_dataset(train)
    worlds = [rebuild_world(train, r) for r in range(train.runs)]
    collect = EvalConfig(backend=config.eval.backend, diagonal=config.eval.diagonal, on_collision="stay",
                         loop_window=0, step_cap_factor=config.eval.step_cap_factor, physics=config.eval.physics)
    out = []
    model = None
    for i in range(config.iterations + 1):
        beta = config.beta_at(i)
        if i > 0:
            mix = MixturePolicy(ModelPolicy(model, features, "learner"), beta, config.seed * 1000 + i)
            eps = run_episodes(mix, worlds, collect)
            new = [label_rows(w, r, e.cells[:-1], e.sensors, rule) for r, (w, e) in enumerate(zip(worlds, eps))]
            data = pd.concat([data, *new], ignore_index=True)
        model = fit(make_model, features, data)
        summary, _ = evaluate(ModelPolicy(model, features), train.world, config.eval_worlds, config.seed, config.eval)
        it = Iteration(i, beta, len(data), summary, model)
        out.append(it)
        if on_iteration is not None:
            on_iteration(it)
    return out
