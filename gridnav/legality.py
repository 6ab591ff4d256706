"""Which moves an observation's rays show legal, and masking the others: the one rule that the
planners (bug2, mapping) and the learned memory policies (the GRU, the egomap model) share."""

from __future__ import annotations

import numpy as np

from .sensors import lattice_readings, lattice_rays


def free_neighbour_mask(reads: np.ndarray, rule: int) -> np.ndarray:
    """(N,) bitmask of the moves the rays show legal: neighbour free (reading >= 0.5) and, under
    no-corner-cut (``rule`` 1), both orthogonal neighbours of a diagonal move free too."""
    free = reads[:, :8] >= 0.5
    ok = free.copy()
    if rule == 1:
        for i in (1, 3, 5, 7):
            ok[:, i] &= free[:, i - 1] & free[:, (i + 1) % 8]
    return (ok * (1 << np.arange(8))).sum(axis=1)


def legal_moves(reads: np.ndarray, rule: int) -> np.ndarray:
    """(N, 8) bool: the moves of :func:`free_neighbour_mask` as a table, ``reads`` the (N, 8)
    lattice readings; a row where the rays show no move legal is all True (nothing to mask by)."""
    masks = free_neighbour_mask(np.asarray(reads, dtype=np.float64).reshape(-1, 8), rule)
    ok = ((masks[:, None] >> np.arange(8)[None, :]) & 1) == 1
    return ok | ~ok.any(axis=1, keepdims=True)


def observation_legal_moves(obs: np.ndarray, rays: int, rule: int) -> np.ndarray:
    """:func:`legal_moves` of environment observation vectors (N, D) that lead with their
    ``rays`` readings (the Gymnasium envs' ray feature sets; ray i * rays/8 is move i)."""
    obs = np.asarray(obs)
    return legal_moves(obs.reshape(-1, obs.shape[-1])[:, lattice_rays(rays)], rule)


def mask_illegal(scores: np.ndarray, obs, rule: int) -> np.ndarray:
    """``scores`` (N, 8) with the moves the rows' rays show illegal under ``rule`` set to -inf
    (rows where every move is illegal are left as they are)."""
    return np.where(legal_moves(lattice_readings(obs), rule), scores, -np.inf)
