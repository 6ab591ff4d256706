"""Imitation for memory policies: behaviour cloning and DAgger for learners whose move depends on
the episode so far (the GRU of :mod:`gridnav.models.gru`, a classifier on the ``egomap``
features of :mod:`gridnav.mapfeatures`), with labels from either expert:

- ``astar``: the full-map A* expert (:class:`gridnav.evaluate.ExpertPolicy`, the optimal move
  closest in bearing to the goal, the rule of :func:`gridnav.dagger.label_rows`);
- ``mapping``: :class:`gridnav.policies.MappingPolicy` run beside the robot on the same
  observations, so its label is what planning on the robot's own map would do from this history
  (a memory policy can in principle match it exactly; the A* expert sees what the robot cannot).

Data are whole episodes in the training worlds (:class:`EpisodeLog`): iteration 0 is the expert
driving (behaviour cloning); iteration i >= 1 the mixture "expert's move with probability
beta_i, else the learner's" (per-episode coin streams), every visited state labelled by the
expert; logs are aggregated and the learner refitted from scratch each iteration, then scored in
fresh evaluation worlds (:func:`gridnav.evaluate.evaluate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..dagger import Iteration
from ..dataset import rebuild_world
from ..errors import ConfigError
from ..evaluate import ExpertPolicy, ModelPolicy, Policy, evaluate, run_episodes, summarize
from ..features import feature_matrix
from ..mapfeatures import EGOMAP, MapFeaturePolicy, MapTracker
from ..models import fit_model
from ..models.gru import GRUConfig, GRUPolicy, fit_gru, step_features
from .mapping import MappingPolicy

EXPERTS = ("astar", "mapping")
OBS_COLUMNS = [f"sensor_{i}" for i in range(8)] + ["distance_to_goal", "goal_direction", "cell_x", "cell_y"]


def make_expert(name: str):
    """The label source ``astar`` or ``mapping`` as a Policy."""
    if name not in EXPERTS:
        raise ConfigError("expert", name, "one of " + ", ".join(EXPERTS))
    return ExpertPolicy() if name == "astar" else MappingPolicy()


@dataclass
class EpisodeLog:
    """One episode's steps: raw observations (T, 12) in :data:`OBS_COLUMNS` order, the moves
    executed (T,) and the expert's labels (T,)."""

    obs: list = field(default_factory=list)
    executed: list = field(default_factory=list)
    labels: list = field(default_factory=list)

    def arrays(self):
        return (np.array(self.obs, dtype=np.float64).reshape(-1, len(OBS_COLUMNS)),
                np.array(self.executed, dtype=np.int64), np.array(self.labels, dtype=np.int64))


class Recorder(Policy):
    """A Policy that drives the mixture of ``expert`` (share ``beta``) and ``learner`` (None:
    the expert alone) and logs every step with the expert's label."""

    memoryless = False  # its expert and coin flips carry state

    def __init__(self, expert, learner=None, beta: float = 1.0, seed: int = 0):
        self.expert, self.learner, self.beta, self.seed = expert, learner, beta, seed
        self.name = "recorder"

    def reset(self, worlds, diagonal, first_index=0):
        self.expert.reset(worlds, diagonal, first_index)
        if self.learner is not None:
            self.learner.reset(worlds, diagonal, first_index)
        self._rngs = [np.random.default_rng([self.seed, i]) for i in range(len(worlds))]
        self.logs = [EpisodeLog() for _ in worlds]

    def act(self, obs, episodes):
        episodes = np.asarray(episodes, dtype=np.int64)
        label = np.asarray(self.expert.act(obs, episodes), dtype=np.int64)
        moves = label
        if self.learner is not None:
            mine = np.asarray(self.learner.act(obs, episodes), dtype=np.int64)
            use = np.array([self._rngs[e].random() < self.beta for e in episodes], dtype=bool)
            moves = np.where(use, label, mine)
            self.learner.executed(episodes, moves)
        rows = np.column_stack([np.asarray(obs[c], dtype=np.float64) for c in OBS_COLUMNS])
        for k, e in enumerate(episodes):
            log = self.logs[e]
            log.obs.append(rows[k])
            log.executed.append(int(moves[k]))
            log.labels.append(int(label[k]))
        return moves


def obs_dict(rows: np.ndarray) -> dict:
    return {c: rows[:, k] for k, c in enumerate(OBS_COLUMNS)}


def replay_features(logs, size: int, make_tracker) -> list[np.ndarray]:
    """Per-episode feature matrices of a history-dependent feature set, rebuilt by replaying the
    logged observations in lockstep through ``make_tracker(episodes, size)`` (``.features``)."""
    arrays = [log.arrays()[0] for log in logs]
    tracker = make_tracker(len(logs), size)
    out: list[list] = [[] for _ in logs]
    longest = max((len(a) for a in arrays), default=0)
    for t in range(longest):
        eps = np.array([i for i, a in enumerate(arrays) if len(a) > t], dtype=np.int64)
        rows = np.vstack([arrays[i][t] for i in eps])
        feats = tracker.features(obs_dict(rows), eps)
        for k, i in enumerate(eps):
            out[i].append(feats[k])
    return [np.array(f) for f in out]


# ----------------------------------------------------------------------------- learners

class GRULearner:
    """The GRU: sequences of step features, labels per step."""

    kind = "gru"

    def __init__(self, config=None, progress=None, refit_epochs: int | None = 4):
        """``refit_epochs``: after iteration 0, go on training the last model on the aggregate
        for this many epochs (None: refit from scratch for ``config.epochs``)."""
        self.config, self.progress, self.refit_epochs = config or GRUConfig(), progress, refit_epochs
        self._last = None

    def fit(self, logs, size):
        seqs, labels = [], []
        for log in logs:
            rows, executed, y = log.arrays()
            if not len(rows):
                continue
            prev = np.concatenate([[-1], executed[:-1]])
            seqs.append(step_features(obs_dict(rows), rows[0, 10], rows[0, 11], prev))
            labels.append(y)
        warm = self._last is not None and self.refit_epochs is not None
        self._last = fit_gru(seqs, labels, self.config, self.progress, init=self._last if warm else None,
                             epochs=self.refit_epochs if warm else None)
        return self._last

    def policy(self, model):
        return GRUPolicy(model)


class ClassifierLearner:
    """A classifier of :mod:`gridnav.models` on one feature set (``egomap``: the robot's map)."""

    def __init__(self, make_model: Callable[[], object], features: str):
        self.make_model, self.features = make_model, features
        self.kind = features

    def fit(self, logs, size):
        if self.features == EGOMAP:
            X = np.concatenate(replay_features(logs, size, MapTracker))
        else:
            X = feature_matrix(obs_dict(np.concatenate([log.arrays()[0] for log in logs])), self.features)
        y = np.concatenate([log.arrays()[2] for log in logs])
        return fit_model(self.make_model(), X, y)

    def policy(self, model):
        return MapFeaturePolicy(model) if self.features == EGOMAP else ModelPolicy(model, self.features, "learner")


def memory_dagger(learner, config, expert: str = "astar",
                  on_iteration: Callable[[Iteration], None] | None = None,
                  worlds=None, eval_on=None) -> list[Iteration]:
    """Behaviour cloning then ``config.iterations`` DAgger iterations (a
    :class:`gridnav.dagger.DaggerConfig`: its training worlds, beta schedule, evaluation) for a
    ``GRULearner`` or ``ClassifierLearner``, labels from ``expert`` (``astar`` or ``mapping``).
    ``worlds`` replaces the config's training worlds and ``eval_on`` its evaluation worlds by
    given lists of worlds (hand-made families, as in the tests)."""
    make_expert(expert)
    train = config.train
    if worlds is None:
        worlds = [rebuild_world(train, r) for r in range(train.runs)]
    size = worlds[0].size
    collect = config.collect_config()
    logs: list[EpisodeLog] = []
    out, model = [], None
    for i in range(config.iterations + 1):
        beta = 1.0 if i == 0 else config.beta_at(i)
        rec = Recorder(make_expert(expert), None if i == 0 else learner.policy(model), beta, config.mixture_seed(i))
        run_episodes(rec, worlds, collect, seed=config.seed)
        logs.extend(rec.logs)
        model = learner.fit(logs, size)
        if eval_on is None:
            summary, _ = evaluate(learner.policy(model), train.world, config.eval_worlds, config.seed, config.eval)
        else:
            summary = summarize(run_episodes(learner.policy(model), eval_on, config.eval, seed=config.seed),
                                seed=config.seed)
        it = Iteration(i, beta, sum(len(log.labels) for log in logs), summary, model)
        out.append(it)
        if on_iteration is not None:
            on_iteration(it)
    return out
