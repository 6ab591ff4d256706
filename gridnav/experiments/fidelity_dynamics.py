"""The expert replayed in physics, for the fidelity study: collision-free completion with each
failure classified, the dynamic body's behaviour (time per move in simulated seconds, overshoot
and settling error in cells, contacts, success and SPL), and the label changes between the two
diagonal rules."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gridnav.directions import IS_DIAGONAL
from gridnav.expert import optimal_moves

from physics.replay import Replay, is_squeeze, path_actions

from .fidelity_samples import KINDS


@dataclass
class ExpertCounts:
    episodes: int = 0
    completed: int = 0
    no_path: int = 0
    moves: int = 0
    collisions: int = 0
    timeouts: int = 0
    squeeze_collisions: int = 0
    unexpected: int = 0
    """Failures that are not squeezes, plus squeezes that arrived."""


@dataclass
class DynamicsRecord:
    """What the dynamic body did over the expert replays of one rule."""

    move_time: dict = field(default_factory=lambda: {k: [] for k in KINDS})
    overshoot: list = field(default_factory=list)
    settle_error: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    completed: list = field(default_factory=list)
    spl: list = field(default_factory=list)

    def add(self, rep: Replay) -> None:
        if not rep.has_path:
            return
        for o, a in zip(rep.outcomes, path_actions(rep.path)):
            if o.status == "arrived":
                self.move_time["diagonal" if IS_DIAGONAL[a] else "axis"].append(o.sim_time)
                self.overshoot.append(getattr(o, "overshoot", 0.0))
                self.settle_error.append(getattr(o, "settle_error", 0.0))
        self.contacts.append(rep.contacts)
        self.completed.append(rep.completed)
        self.spl.append(rep.spl)

    def summary(self) -> dict:
        def mean(v):
            return float(np.mean(v)) if len(v) else float("nan")

        def top(v):
            return float(np.max(v)) if len(v) else float("nan")

        return {"episodes": len(self.spl), "success": mean(self.completed), "spl": mean(self.spl),
                "moves_arrived": sum(len(v) for v in self.move_time.values()),
                "time_per_move_axis": mean(self.move_time["axis"]),
                "time_per_move_diagonal": mean(self.move_time["diagonal"]),
                "overshoot_mean": mean(self.overshoot), "overshoot_max": top(self.overshoot),
                "settle_error_mean": mean(self.settle_error), "settle_error_max": top(self.settle_error),
                "contacts_per_episode": mean(self.contacts)}



def score_replay(stats: ExpertCounts, rep: Replay, occ) -> None:
    if not rep.has_path:
        stats.no_path += 1
        return
    stats.episodes += 1
    stats.completed += rep.completed
    stats.moves += len(rep.outcomes)
    path = rep.path
    for k, out in enumerate(rep.outcomes):
        a = path_actions(path[k:k + 2])[0]
        squeeze = is_squeeze(occ, path[k], a)
        if out.status == "arrived":
            stats.unexpected += squeeze
            continue
        stats.collisions += out.status == "collision"
        stats.timeouts += out.status == "timeout"
        if out.status == "collision" and squeeze:
            stats.squeeze_collisions += 1
        else:
            stats.unexpected += 1



def label_changes(labels: dict, occ, goal, free_path, nc_path) -> None:
    actions = path_actions(free_path)
    labels["runs"] += 1
    labels["rows"] += len(actions)
    if nc_path is None:
        labels["runs_no_path_no_corner_cut"] += 1
        mask = np.zeros(occ.shape, dtype=np.uint8)
    else:
        mask = optimal_moves(occ, goal, "no-corner-cut")
    nc_pairs = set()
    if nc_path is not None:
        nc_pairs = set(zip(nc_path[:-1], path_actions(nc_path)))
        labels["runs_path_changed"] += tuple(free_path) != tuple(nc_path)
    else:
        labels["runs_path_changed"] += 1
    for cell, a in zip(free_path[:-1], actions):
        x, y = cell
        labels["changed"] += not (int(mask[y, x]) >> a & 1)
        labels["illegal"] += is_squeeze(occ, cell, a)
        labels["path_rows_changed"] += (cell, a) not in nc_pairs

