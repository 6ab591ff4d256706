"""DAgger (Ross, Gordon and Bagnell 2011) and a full-coverage expert baseline.

One loop (:func:`dagger`) for every :class:`Learner`. Iteration 0 is behaviour cloning on the
learner's demonstrations (a classifier: the A* dataset; a memory learner: the expert's logged
episodes). Iteration i >= 1 rolls out the mixture "expert with probability beta_i, else the
learner" in the training worlds, labels every visited state with the expert's move, aggregates
and refits. Each iteration's learner is scored in fresh evaluation worlds (:mod:`gridnav.evaluate`).

On a map (``train.map``, :class:`gridnav.dataset.DatasetMap` with the map attached) the training
worlds are the dataset's runs, start and goal drawn on the map from the run streams, and the
evaluation worlds are drawn on the same map from the evaluation streams (:func:`gridnav.evaluate.eval_rng`),
as random evaluation worlds are: the two streams never meet. Only a learner with
:attr:`Learner.runs_on_maps` (the classifiers on dataset rows) runs there.

One diagonal rule decides every label: :attr:`DaggerConfig.rule`, the evaluation expert's rule
(``eval.expert_rule``). The iteration-0 dataset is generated under ``train.world.diagonal``, so a
config whose two rules differ is refused (ConfigError) instead of mixing labels of two experts.

Readings: the rows labelled from rollouts carry the sensor readings exactly as the backend gave
them (float64, unrounded), which is what evaluation feeds the model; on the grid they are whole
numbers anyway, in physics the model is trained on the same readings it is later scored on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from .dataset import DTYPES, DatasetConfig, columns, dtypes, generate_dataset, map_worlds, rebuild_worlds
from .directions import closest_to_bearing
from .errors import ConfigError
from .evaluate import EvalConfig, ExpertPolicy, ModelPolicy, Policy, eval_rng, evaluate, run_episodes, summarize
from .expert import optimal_moves
from .features import feature_matrix
from .models import fit_model
from .sensors import goal_features, grid_sensors
from .validate import MAX_SEED, check_int, check_number
from .world import GridWorld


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
        """The expert's share of iteration ``i`` 's rollouts (1 at iteration 0: the expert alone)."""
        return 1.0 if i == 0 else self.beta * self.decay ** (i - 1)

    def collect_config(self, rays: int = 8) -> EvalConfig:
        """How the label-gathering rollouts run: the evaluation's backend, rule, step cap and
        options with ``rays`` sensors, the agent staying after a collision, no loop rule, no
        sub-step trace (a backend's batch steps them together)."""
        ev = self.eval
        return EvalConfig(backend=ev.backend, diagonal=ev.diagonal, on_collision="stay", loop_window=0,
                          step_cap_factor=ev.step_cap_factor, options=ev.options, rays=rays, trace=False)

    def mixture_seed(self, i: int) -> int:
        """The seed of iteration ``i``'s mixture coin flips."""
        return self.seed * 1000 + i


OBS_COLUMNS = [f"sensor_{i}" for i in range(8)] + ["distance_to_goal", "goal_direction", "cell_x", "cell_y"]
"""The observation fields an :class:`EpisodeLog` keeps, in its column order."""


@dataclass
class EpisodeLog:
    """One episode's steps in a world of side ``size``: raw observations (T, 12) in
    :data:`OBS_COLUMNS` order, the moves executed (T,) and the expert's labels (T,)."""

    size: int
    obs: list = field(default_factory=list)
    executed: list = field(default_factory=list)
    labels: list = field(default_factory=list)

    def arrays(self):
        return (np.array(self.obs, dtype=np.float64).reshape(-1, len(OBS_COLUMNS)),
                np.array(self.executed, dtype=np.int64), np.array(self.labels, dtype=np.int64))


class Mixture(Policy):
    """The expert's move with probability ``beta``, else the learner's (``learner`` None: the
    expert alone); each episode has its own coin stream, keyed on its world's index. With ``log``,
    every step's observation, executed move and expert label go to :attr:`logs` (an
    :class:`EpisodeLog` per world)."""

    memoryless = False  # its coin flips are random draws: a revisit proves no cycle

    def __init__(self, expert: Policy, learner: Policy | None, beta: float, seed: int, log: bool = False):
        self.expert, self.learner, self.beta, self.seed, self.log = expert, learner, beta, seed, log
        self.name = f"mixture({beta:g})"
        self.logs: list[EpisodeLog] | None = None

    def reset(self, worlds, diagonal, first_index: int = 0):
        self.expert.reset(worlds, diagonal, first_index)
        if self.learner is not None:
            self.learner.reset(worlds, diagonal, first_index)
        self._rngs = [np.random.default_rng([self.seed, first_index + i]) for i in range(len(worlds))]
        self.logs = [EpisodeLog(w.size) for w in worlds] if self.log else None

    def act(self, obs, episodes):
        episodes = np.asarray(episodes, dtype=np.int64)
        if self.learner is None:
            moves = label = np.asarray(self.expert.act(obs, episodes), dtype=np.int64)
        else:
            moves = np.asarray(self.learner.act(obs, episodes), dtype=np.int64)
            if self.beta > 0.0 or self.log:
                label = np.asarray(self.expert.act(obs, episodes), dtype=np.int64)
                use = np.array([self._rngs[e].random() < self.beta for e in episodes], dtype=bool)
                moves = np.where(use, label, moves)
            self.learner.executed(episodes, moves)
        if self.log:
            rows = np.column_stack([np.asarray(obs[c], dtype=np.float64) for c in OBS_COLUMNS])
            for k, e in enumerate(episodes):
                self.logs[e].obs.append(rows[k])
                self.logs[e].executed.append(int(moves[k]))
                self.logs[e].labels.append(int(label[k]))
        return moves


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
    for r, w in enumerate(rebuild_worlds(config, range(config.runs))):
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
    """Training rows after aggregation (dataset rows, or labelled steps of logged episodes)."""
    summary: dict
    """Evaluation metrics of this iteration's learner."""
    model: object = None


class Learner:
    """What :func:`dagger` trains: it gathers data (iteration 0: the expert's demonstrations;
    then rollouts of a :class:`Mixture`, every visited state labelled by the expert), fits a
    model on all of it and drives as a Policy. :class:`DatasetLearner` learns from dataset rows;
    the memory learners of :mod:`gridnav.policies.imitation` from whole logged episodes."""

    name = "learner"
    logs_episodes = False
    """True: it learns from :class:`EpisodeLog` s, which its rollouts fill in this process (so
    no executor can run them)."""
    runs_on_maps = False
    """True: :func:`dagger` may train it on a map's worlds (``config.train.map``)."""

    def expert(self) -> Policy:
        """A fresh labelling expert."""
        return ExpertPolicy()

    def policy(self, model) -> Policy:
        raise NotImplementedError

    def fit(self, data):
        raise NotImplementedError

    def rows(self, data) -> int:
        return len(data)

    def aggregate(self, data, new):
        return new if data is None else data + new

    def mixture(self, model, beta: float, seed: int) -> Mixture:
        """The rollout policy: the expert (share ``beta``) and ``model`` (None: the expert alone)."""
        return Mixture(self.expert(), None if model is None else self.policy(model), beta, seed, self.logs_episodes)

    def gather(self, mixture: Mixture, worlds, config: DaggerConfig, executor):
        """The labelled data of ``mixture`` 's rollouts in ``worlds``."""
        raise NotImplementedError

    def demonstrations(self, config: DaggerConfig, worlds, executor):
        """Iteration 0's data: the expert's own rollouts in ``worlds``."""
        return self.gather(self.mixture(None, 1.0, config.mixture_seed(0)), worlds, config, executor)


class DatasetLearner(Learner):
    """A classifier of :mod:`gridnav.models` on a feature set of dataset rows: iteration 0 is
    ``config.train`` 's A* dataset, each rollout's visited states become rows by :func:`label_rows`."""

    runs_on_maps = True

    def __init__(self, make_model: Callable[[], object], features: str):
        self.make_model, self.features, self.name = make_model, features, features

    def policy(self, model) -> Policy:
        return ModelPolicy(model, self.features)

    def fit(self, data: pd.DataFrame):
        return fit(self.make_model, self.features, data)

    def aggregate(self, data, new):
        return new if data is None else pd.concat([data, new], ignore_index=True)

    def gather(self, mixture, worlds, config, executor):
        eps = run_episodes(mixture, worlds, config.collect_config(config.train.rays), seed=config.seed,
                           executor=executor)
        return pd.concat([label_rows(w, r, e.cells[:-1], e.sensors, config.rule)
                          for r, (w, e) in enumerate(zip(worlds, eps))], ignore_index=True)

    def demonstrations(self, config, worlds, executor):
        return generate_dataset(config.train, executor=executor)


def fit(make_model: Callable[[], object], features: str, df: pd.DataFrame):
    """A fresh estimator from ``make_model`` fitted on ``df``'s feature set ``features``."""
    return fit_model(make_model(), feature_matrix(df, features), df["action"].to_numpy())


def dagger(learner: Learner, config: DaggerConfig = DaggerConfig(),
           on_iteration: Callable[[Iteration], None] | None = None, executor=None,
           worlds: Sequence[GridWorld] | None = None, eval_on: Sequence[GridWorld] | None = None) -> list[Iteration]:
    """Behaviour cloning then ``config.iterations`` DAgger iterations of ``learner``; returns
    them all. ``executor`` (:mod:`gridnav.parallel`, e.g. Ray) runs the dataset, rollouts and
    evaluations in chunks of worlds (the fits stay here; the results are the same); a learner
    that logs episodes refuses one. ``worlds`` and ``eval_on`` replace the config's training and
    evaluation worlds by given lists (hand-made families, as in the tests). On a map
    (``config.train.map``) both default to worlds on the map (module docstring)."""
    if executor is not None and learner.logs_episodes:
        raise ConfigError("executor", type(executor).__name__,
                          f"None: the {learner.name} learner logs its rollouts in this process")
    train = config.train
    if train.map is not None and not learner.runs_on_maps:
        raise ConfigError("learner", learner.name, "a classifier on dataset rows (DatasetLearner) on a map: this "
                                                   "learner does not run on a map's worlds")
    worlds = rebuild_worlds(train, range(train.runs)) if worlds is None else worlds
    if eval_on is None and train.map is not None:  # the evaluation streams, on the map
        eval_on = map_worlds(train, (eval_rng(config.seed, i) for i in range(config.eval_worlds)))
    scoring = replace(config.eval, rays=train.rays)  # the learner reads the training data's rays
    out, data, model = [], None, None
    for i in range(config.iterations + 1):
        beta = config.beta_at(i)
        new = (learner.demonstrations(config, worlds, executor) if i == 0 else
               learner.gather(learner.mixture(model, beta, config.mixture_seed(i)), worlds, config, executor))
        data = learner.aggregate(data, new)
        model = learner.fit(data)
        policy = learner.policy(model)
        if eval_on is None:
            summary, _ = evaluate(policy, train.world, config.eval_worlds, config.seed, scoring, executor=executor)
        else:
            eps = run_episodes(policy, eval_on, scoring, seed=config.seed, executor=executor)
            summary = summarize(eps, seed=config.seed)
        it = Iteration(i, beta, learner.rows(data), summary, model)
        out.append(it)
        if on_iteration is not None:
            on_iteration(it)
    return out
