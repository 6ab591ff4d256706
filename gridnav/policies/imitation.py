"""Imitation for memory policies: the DAgger learners (:class:`gridnav.dagger.Learner`) whose
move depends on the episode so far (the GRU of :mod:`gridnav.models.gru`, a classifier on the
``egomap`` features of :mod:`gridnav.mapfeatures`), or that learn from the mapping expert:

- ``astar``: the full-map A* expert (:class:`gridnav.evaluate.ExpertPolicy`, the optimal move
  closest in bearing to the goal, the rule of :func:`gridnav.dagger.label_rows`);
- ``mapping``: :class:`gridnav.policies.MappingPolicy` run beside the robot on the same
  observations, so its label is what planning on the robot's own map would do from this history
  (a memory policy can in principle match it exactly; the A* expert sees what the robot cannot).

Their data are whole episodes in the training worlds (:class:`gridnav.dagger.EpisodeLog`),
iteration 0 the expert driving; they are refitted on the aggregate each iteration.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..dagger import OBS_COLUMNS, Learner
from ..errors import ConfigError
from ..evaluate import ExpertPolicy, ModelPolicy, run_episodes
from ..features import feature_matrix
from ..mapfeatures import EGOMAP, MapFeaturePolicy, MapTracker
from ..models import fit_model
from ..models.gru import GRUConfig, GRUPolicy, fit_gru, step_features
from .mapping import MappingPolicy

EXPERTS = ("astar", "mapping")


def make_expert(name: str):
    """The label source ``astar`` or ``mapping`` as a Policy."""
    if name not in EXPERTS:
        raise ConfigError("expert", name, "one of " + ", ".join(EXPERTS))
    return ExpertPolicy() if name == "astar" else MappingPolicy()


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


class EpisodeLearner(Learner):
    """A learner on logged episodes, labelled by ``expert`` (``astar`` or ``mapping``)."""

    logs_episodes = True

    def __init__(self, expert: str = "astar"):
        make_expert(expert)
        self.expert_name = expert

    def expert(self):
        return make_expert(self.expert_name)

    def rows(self, logs) -> int:
        return sum(len(log.labels) for log in logs)

    def gather(self, mixture, worlds, config, executor):
        run_episodes(mixture, worlds, config.collect_config(config.train.rays), seed=config.seed)
        return mixture.logs


class GRULearner(EpisodeLearner):
    """The GRU: sequences of step features, labels per step."""

    name = "gru"

    def __init__(self, config=None, progress=None, refit_epochs: int | None = 4, expert: str = "astar"):
        """``refit_epochs``: after iteration 0, go on training the last model on the aggregate
        for this many epochs (None: refit from scratch for ``config.epochs``)."""
        super().__init__(expert)
        self.config, self.progress, self.refit_epochs = config or GRUConfig(), progress, refit_epochs
        self._last = None

    def fit(self, logs):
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


class ClassifierLearner(EpisodeLearner):
    """A classifier of :mod:`gridnav.models` on one feature set (``egomap``: the robot's map)
    of logged episodes."""

    def __init__(self, make_model: Callable[[], object], features: str, expert: str = "astar"):
        super().__init__(expert)
        self.make_model, self.features, self.name = make_model, features, features

    def fit(self, logs):
        if self.features == EGOMAP:
            X = np.concatenate(replay_features(logs, logs[0].size, MapTracker))
        else:
            X = feature_matrix(obs_dict(np.concatenate([log.arrays()[0] for log in logs])), self.features)
        y = np.concatenate([log.arrays()[2] for log in logs])
        return fit_model(self.make_model(), X, y)

    def policy(self, model):
        return MapFeaturePolicy(model) if self.features == EGOMAP else ModelPolicy(model, self.features)
