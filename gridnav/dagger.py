"""DAgger (Ross, Gordon and Bagnell 2011) and a full-coverage expert baseline.

Iteration 0 is plain behaviour cloning on the A* dataset. Iteration i >= 1 rolls out the mixture
"expert with probability beta_i, else the learner" in the training worlds, labels every visited
state with an optimal move looked up in the goal distance field, aggregates and refits. Each
iteration's learner is scored in fresh evaluation worlds (:mod:`gridnav.evaluate`).

One diagonal rule decides every label: :attr:`DaggerConfig.rule`, the evaluation expert's rule
(``eval.expert_rule``). The iteration-0 dataset is generated under ``train.world.diagonal``, so a
config whose two rules differ is refused (ConfigError) instead of mixing labels of two experts.

Readings: the rows labelled from rollouts carry the sensor readings exactly as the backend gave
them (float64, unrounded), which is what evaluation feeds the model; on the grid they are whole
numbers anyway, in physics the model is trained on the same readings it is later scored on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pandas as pd

from .dataset import DTYPES, DatasetConfig, columns, dtypes, generate_dataset, rebuild_world
from .directions import closest_to_bearing
from .errors import ConfigError
from .evaluate import EvalConfig, ExpertPolicy, ModelPolicy, Policy, evaluate, run_episodes
from .expert import optimal_moves
from .features import feature_matrix
from .models import fit_model
from .sensors import goal_features, grid_sensors
from .validate import MAX_SEED, check_int, check_number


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
    """Root of the mixture's coin flips and of the evaluation worlds (0 <= seed < 2**63)."""

    def __post_init__(self):
        check_int("iterations", self.iterations, 0)
        check_number("beta", self.beta, 0.0, 1.0)
        check_number("decay", self.decay, 0.0, 1.0)
        check_int("eval_worlds", self.eval_worlds, 1)
        check_int("seed", self.seed, 0, MAX_SEED)
        if not isinstance(self.train, DatasetConfig):
            raise ConfigError("train", self.train, "a DatasetConfig")
        if not isinstance(self.eval, EvalConfig):
            raise ConfigError("eval", self.eval, "an EvalConfig")
        if self.train.world.diagonal != self.rule:
            raise ConfigError("train.world.diagonal", self.train.world.diagonal,
                              f"{self.rule!r}, the evaluation expert's rule (backend {self.eval.backend!r}), "
                              "so every iteration is labelled by one expert")

    @property
    def rule(self) -> str:
        """The diagonal rule of every label: the iteration-0 dataset's and the relabelling's."""
        return self.eval.expert_rule

    def beta_at(self, i: int) -> float:
        return 0.0 if i == 0 else self.beta * self.decay ** (i - 1)

    def collect_config(self, rays: int = 8) -> EvalConfig:
        """How the label-gathering rollouts run: the evaluation's backend, rule, step cap and
        options with ``rays`` sensors, the agent staying after a collision, no loop rule."""
        ev = self.eval
        return EvalConfig(backend=ev.backend, diagonal=ev.diagonal, on_collision="stay", loop_window=0,
                          step_cap_factor=ev.step_cap_factor, options=ev.options, rays=rays)

    def mixture_seed(self, i: int) -> int:
        """The seed of iteration ``i``'s mixture coin flips."""
        return self.seed * 1000 + i


class MixturePolicy(Policy):
    """The expert's move with probability beta, else the learner's; each episode has its own
    random stream."""

    memoryless = False  # its coin flips are random draws: a revisit proves no cycle

    def __init__(self, learner, beta: float, seed: int):
        self.learner, self.beta, self.seed = learner, beta, seed
        self.expert = ExpertPolicy()
        self.name = f"mixture({beta:g})"

    def reset(self, worlds, diagonal, first_index: int = 0):
        self.expert.reset(worlds, diagonal, first_index)
        self.learner.reset(worlds, diagonal, first_index)
        self._rngs = [np.random.default_rng([self.seed, first_index + i]) for i in range(len(worlds))]

    def act(self, obs, episodes):
        mine = self.learner.act(obs, episodes)
        if self.beta == 0.0:
            return mine
        theirs = self.expert.act(obs, episodes)
        use = np.array([self._rngs[e].random() < self.beta for e in episodes])
        return np.where(use, theirs, mine)


def label_rows(world, run_id: int, cells, sensors, rule: str) -> pd.DataFrame:
    """Dataset rows for the states (cells, with the readings seen there) of one world, labelled
    by the distance field under ``rule``: optimal_actions is every optimal move, action the one
    closest in bearing to the goal (:func:`gridnav.directions.closest_to_bearing`). States that
    cannot reach the goal, and the goal itself, are dropped. Integer readings keep the dataset's
    sensor dtype; float readings (a backend's) are kept as given, unrounded, in float64."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    masks = optimal_moves(world.occupancy, world.goal, rule)
    m = masks[cells[:, 1], cells[:, 0]]
    keep = m > 0
    sens = np.asarray(sensors)
    sens = sens.reshape(len(cells), -1) if sens.size else sens.reshape(0, 8)
    n = sens.shape[1]  # 8, 16 or 32 rays; 8-ray integer counts keep the dataset's int16
    sens_dtype = DTYPES["sensor_0"] if np.issubdtype(sens.dtype, np.integer) and n == 8 else np.float64
    cells, m, sens = cells[keep], m[keep], sens[keep].astype(sens_dtype)
    distance, direction = goal_features(cells[:, 0], cells[:, 1], world.goal[0], world.goal[1])
    cols = {"timestamp": np.zeros(len(cells), np.int64), "run_id": np.full(len(cells), run_id),
            "position_x": cells[:, 0], "position_y": cells[:, 1],
            **{f"sensor_{i}": sens[:, i] for i in range(n)},
            "distance_to_goal": distance, "goal_direction": direction,
            "action": closest_to_bearing(m, direction), "optimal_actions": m}
    types = {**dtypes(n), **{f"sensor_{i}": sens_dtype for i in range(n)}}
    return pd.DataFrame({c: np.asarray(cols[c]).astype(types[c]) for c in columns(n)})


def full_coverage_dataset(config: DatasetConfig) -> pd.DataFrame:
    """Every free cell of every training world that can reach the goal, labelled by the expert."""
    frames = []
    for r in range(config.runs):
        w = rebuild_world(config, r)
        ys, xs = np.nonzero(~w.occupancy)
        cells = np.column_stack([xs, ys])
        frames.append(label_rows(w, r, cells, grid_sensors(w.occupancy, cells, config.rays), config.world.diagonal))
    df = pd.concat(frames, ignore_index=True)
    df["timestamp"] = np.arange(len(df))
    return df


@dataclass
class Iteration:
    iteration: int
    beta: float
    rows: int
    """Training rows after aggregation (the classifier loop's dataset rows, the memory loop's
    labelled steps)."""
    summary: dict
    """Evaluation metrics of this iteration's learner."""
    model: object = None


def fit(make_model: Callable[[], object], features: str, df: pd.DataFrame):
    """A fresh estimator from ``make_model`` fitted on ``df``'s feature set ``features``."""
    return fit_model(make_model(), feature_matrix(df, features), df["action"].to_numpy())


def dagger(make_model: Callable[[], object], features: str, config: DaggerConfig = DaggerConfig(),
           on_iteration: Callable[[Iteration], None] | None = None, executor=None) -> list[Iteration]:
    """Run behaviour cloning then ``config.iterations`` DAgger iterations; returns them all.
    ``executor`` (:mod:`gridnav.parallel`, e.g. Ray) generates the dataset and runs the
    rollouts and evaluations in chunks of worlds (the fits stay here); the results are the same."""
    train = config.train
    rule = config.rule  # == train.world.diagonal, checked by DaggerConfig
    data = generate_dataset(train, executor=executor)
    worlds = [rebuild_world(train, r) for r in range(train.runs)]
    collect = config.collect_config(train.rays)
    scoring = replace(config.eval, rays=train.rays)  # the learner reads the training data's rays
    out = []
    model = None
    for i in range(config.iterations + 1):
        beta = config.beta_at(i)
        if i > 0:
            mix = MixturePolicy(ModelPolicy(model, features, "learner"), beta, config.mixture_seed(i))
            eps = run_episodes(mix, worlds, collect, executor=executor)
            new = [label_rows(w, r, e.cells[:-1], e.sensors, rule) for r, (w, e) in enumerate(zip(worlds, eps))]
            data = pd.concat([data, *new], ignore_index=True)
        model = fit(make_model, features, data)
        summary, _ = evaluate(ModelPolicy(model, features), train.world, config.eval_worlds, config.seed, scoring,
                              executor=executor)
        it = Iteration(i, beta, len(data), summary, model)
        out.append(it)
        if on_iteration is not None:
            on_iteration(it)
    return out
