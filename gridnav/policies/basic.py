"""The three policies every evaluation knows by name: the A* ``expert``, ``random`` moves, and a
fitted classifier (:class:`ModelPolicy`); :mod:`gridnav.evaluate` re-exports them."""

from __future__ import annotations

import numpy as np

from ..directions import closest_to_bearing
from ..expert import optimal_moves
from ..features import feature_matrix
from ..models import predict_model
from ..policy import Policy
from ..validate import check_methods, check_seed


class ExpertPolicy(Policy):
    """The A* expert: at every cell, an optimal move from the goal distance field (the one
    closest in bearing to the goal, ties to the lower index) under the backend's rule.

    Memoryless: its move is a fixed function of the cell (the distance field is the world's,
    not a record of the episode); it never re-enters a cell on the grid. The closed loop hands
    it each row's optimal moves (``obs["optimal_moves"]``, from the tables the loop keeps for
    the metrics); elsewhere it computes an episode's field when first asked."""

    name = "expert"
    memoryless = True

    def reset(self, worlds, diagonal, first_index=0):
        self._worlds, self._rule, self._moves = worlds, diagonal, {}

    def act(self, obs, episodes):
        if "optimal_moves" in obs:
            masks = np.asarray(obs["optimal_moves"], dtype=np.int64)
        else:
            x, y = np.asarray(obs["cell_x"], dtype=np.int64), np.asarray(obs["cell_y"], dtype=np.int64)
            masks = np.array([self._field(e)[y[k], x[k]] for k, e in enumerate(episodes)], dtype=np.int64)
        return closest_to_bearing(masks, obs["goal_direction"]).astype(np.int64)

    def _field(self, e: int) -> np.ndarray:
        if e not in self._moves:
            w = self._worlds[e]
            self._moves[e] = optimal_moves(w.occupancy, w.goal, self._rule)
        return self._moves[e]


class RandomPolicy(Policy):
    """Uniform random moves; episode i draws from its own stream, so batching cannot change it.

    Not memoryless in the loop rule's sense: the move is a fresh draw, not a function of the
    observation, so a revisited cell does not mean the same move again (a revisit proves no
    cycle, and the step cap ends its episodes)."""

    name = "random"
    memoryless = False

    def __init__(self, seed: int = 0):
        self.seed = check_seed("seed", seed)

    def reset(self, worlds, diagonal, first_index: int = 0):
        self._rngs = [np.random.default_rng([self.seed, first_index + i]) for i in range(len(worlds))]

    def act(self, obs, episodes):
        return np.array([self._rngs[e].integers(8) for e in episodes], dtype=np.int64)


class ModelPolicy(Policy):
    """A fitted classifier with its feature set: one ``predict`` per step for all rows.
    Memoryless (the feature sets of :mod:`gridnav.features` are functions of the current
    observation; the history-based ``egomap`` runs in :class:`gridnav.mapfeatures.MapFeaturePolicy`)."""

    memoryless = True

    def __init__(self, model, feature_set: str | None = None, name: str | None = None):
        self.model = check_methods("model", model, ("predict",), "a fitted model (with predict)")
        self.feature_set = getattr(model, "feature_set", None) if feature_set is None else feature_set  # checked on use
        self.name = getattr(model, "model_name", "model") if name is None else name

    def act(self, obs, episodes):
        X = feature_matrix(obs, self.feature_set, getattr(self.model, "rays", None))  # a loaded model's own ray count
        return np.asarray(predict_model(self.model, X), dtype=np.int64)
