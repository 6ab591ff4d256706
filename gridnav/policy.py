"""The policy interface of closed-loop evaluation (gridnav.evaluate drives any subclass)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .world import GridWorld


class Policy:
    """A batch of observations -> a batch of moves: the base of every policy evaluation drives
    (subclasses set ``name`` and ``memoryless``, override :meth:`act` and, if they keep
    per-episode state, :meth:`reset`)."""

    name: str = "policy"
    memoryless: bool = False
    """True only when the move is a deterministic function of the current observation (no
    state carried between steps, no random draws). On the grid such a policy that re-enters a
    cell repeats itself for ever, so the loop rule (:attr:`gridnav.evaluate.EvalConfig.loop_window`)
    may end its episode; for any other policy a revisit proves nothing and only the step cap
    ends it. False by default: the safe default, since the rule can then never end an episode
    that could still succeed."""

    def reset(self, worlds: Sequence[GridWorld], diagonal: str, first_index: int = 0) -> None:
        """Called once before the episodes start; ``worlds[i]`` is episode i's world under the
        expert's ``diagonal`` rule, and ``first_index`` the index of ``worlds[0]`` among all the
        evaluation's worlds (non-zero when the worlds run in chunks): a policy whose moves depend
        on the episode (its own random stream per episode) keys them on first_index + i."""

    def act(self, obs: dict[str, np.ndarray], episodes: np.ndarray) -> np.ndarray:
        """Moves (0..7) for the observed rows; ``episodes[k]`` is row k's episode index."""
        raise NotImplementedError

    continuous: bool = False
    """True for a velocity-command policy: the backend's ``drive`` runner
    (:class:`gridnav.backend.BackendSpec`) asks its :meth:`command` instead of :meth:`act`."""

    def command(self, obs: np.ndarray, episodes: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """A continuous policy's (N, 2) velocity commands in [-1, 1] (times the backend's top
        speed): ``obs`` the (N, D) observation vectors of the environment it was trained on,
        ``positions`` (N, 2) the agents' centres (world units), ``episodes[k]`` row k's episode."""
        raise NotImplementedError

    def executed(self, episodes: np.ndarray, moves: np.ndarray) -> None:
        """Told the moves actually made after :meth:`act` when a mixture (DAgger's) overrode some
        of them; a policy that feeds its own last move back (the GRU) records them."""
