"""The ``egomap`` feature set: memory as a map. The robot's own belief map (what its rays have
revealed so far, :class:`gridnav.policies.beliefs.BeliefMaps`), cropped to 11 x 11 cells around
it, north up, as two channels (known free, known blocked; neither = unknown; outside the arena =
blocked), beside the 8 readings, distance_to_goal and the sin/cos of goal_direction.

Because the map is built from the episode's history, the features exist only along an episode:
:class:`MapTracker` keeps one belief map per episode and turns observation rows into feature
rows; :class:`MapFeaturePolicy` drives any classifier fitted on them (a saved model whose feature
set is ``egomap``), in lockstep, one map per episode.
"""

from __future__ import annotations

import numpy as np

from .directions import rule_code
from .features import FEATURE_SETS, feature_matrix
from .legality import mask_illegal
from .models import predict_model
from .policies.beliefs import BeliefMaps, arena_shape, egocentric_crops
from .policy import Policy

EGOMAP = "egomap"
RADIUS = 5
"""Crop half-side, cells (11 x 11)."""
MAP_COLUMNS = [c for c in FEATURE_SETS[EGOMAP] if c.startswith("map_")]
assert len(MAP_COLUMNS) == 2 * (2 * RADIUS + 1) ** 2


class MapTracker:
    """Belief maps of a batch of episodes -> ``egomap`` feature rows; ``shape``: the arena's
    (height, width) in cells, or one int for a square's side."""

    def __init__(self, episodes: int, shape):
        self.maps = BeliefMaps(episodes, shape)

    def columns(self, obs, episodes) -> dict:
        """The observation columns plus the map_* columns, after folding the rows into their maps."""
        self.maps.update(obs, episodes)
        crops = egocentric_crops(self.maps, episodes, obs["cell_x"], obs["cell_y"], RADIUS)
        flat = crops.reshape(len(crops), -1)
        out = dict(obs)
        out.update({c: flat[:, k] for k, c in enumerate(MAP_COLUMNS)})
        return out

    def features(self, obs, episodes) -> np.ndarray:
        return feature_matrix(self.columns(obs, episodes), EGOMAP)


class MapFeaturePolicy(Policy):
    """A classifier on the robot's own egocentric map (feature set ``egomap``).

    ``mask_blocked``: the most probable move among those the rays show free (invalid-action
    masking under the episode's diagonal rule, as :class:`gridnav.models.gru.GRUPolicy`); off: the classifier's ``predict``."""

    memoryless = False  # its map is the episode's past (no loop rule)

    def __init__(self, model, name: str | None = None, mask_blocked: bool = True):
        self.model, self.mask_blocked = model, mask_blocked
        self.name = name or f"{getattr(model, 'model_name', 'model')}+egomap"

    def reset(self, worlds, diagonal, first_index=0):
        self._rule = rule_code(diagonal)
        self.tracker = MapTracker(len(worlds), arena_shape(worlds))

    def act(self, obs, episodes):
        X = self.tracker.features(obs, episodes)
        classes = getattr(self.model, "classes_", None)
        if not self.mask_blocked or classes is None or not hasattr(self.model, "predict_proba"):
            return np.asarray(predict_model(self.model, X), dtype=np.int64)
        proba = np.full((len(X), 8), -1.0)
        proba[:, np.asarray(classes, dtype=np.int64)] = self.model.predict_proba(X)
        return np.argmax(mask_illegal(proba, obs, self._rule), axis=1).astype(np.int64)
