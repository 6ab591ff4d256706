"""Which moves an observation's rays show legal, and masking the others: the one rule that the
planners (bug2, mapping) and the learned memory policies (the GRU, the egomap model) share."""

from __future__ import annotations

import numpy as np

from .sensors import lattice_readings


def free_neighbour_mask(reads: np.ndarray, rule: int) -> np.ndarray:
    """(N,) bitmask of the moves the rays show legal: neighbour free (reading >= 0.5) and, under
    no-corner-cut (``rule`` 1), both orthogonal neighbours of a diagonal move free too."""
    free = reads[:, :8] >= 0.5
    ok = free.copy()
    if rule == 1:
        for i in (1, 3, 5, 7):
            ok[:, i] &= free[:, i - 1] & free[:, (i + 1) % 8]
    return (ok * (1 << np.arange(8))).sum(axis=1)


def mask_illegal(scores: np.ndarray, obs, rule: int) -> np.ndarray:
    """``scores`` (N, 8) with the moves the rows' rays show illegal under ``rule`` set to -inf
    (rows where every move is illegal are left as they are)."""
    masks = free_neighbour_mask(lattice_readings(obs), rule)
    ok = ((masks[:, None] >> np.arange(8)[None, :]) & 1) == 1
    return np.where(ok | ~ok.any(axis=1, keepdims=True), scores, -np.inf)
