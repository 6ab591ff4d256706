"""Closed-loop evaluation: policies driving in new worlds, episodes stepped in lockstep.

Every step, all unfinished episodes are observed together and the policy is asked once for all
of their moves (one batched ``predict``). Episodes run on any backend (:mod:`gridnav.backend`):
the exact grid or the pymunk world, chosen by name. Evaluation worlds come from the stream
``SeedSequence(seed, spawn_key=(EVAL_STREAM, i))``; dataset runs use one-element spawn keys, so
no evaluation world can repeat a training world's draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from .backend import Backend, Singles, backend_spec, ensure_registered
from .backend import make_backend as _make_backend
from .directions import DIAGONAL_RULES, STEP_LENGTH
from .errors import ConfigError
from .expert import astar_with_cost, distance_field, optimal_moves
from .interrupts import check as check_interrupt
from .parallel import chunk_bounds
from .policies.basic import ExpertPolicy, ModelPolicy, RandomPolicy  # noqa: F401 (public)
from .policy import Policy
from .portable import norm
from .sensors import check_rays, goal_features
from .streams import EVAL_STREAM
from .validate import (MAX_RUNS, check_bool, check_callable, check_choice, check_columns, check_instance, check_int,
                       check_items, check_methods, check_number, check_policy, check_real_array, check_seed)
from .world import GridWorld, WorldConfig, generate_world

OUTCOMES = ("success", "collision", "loop", "timeout")
ON_COLLISION = ("end", "stay")
DEVIATION_BUCKETS = ("0-1", "2-3", "4+")


def eval_rng(seed: int, index: int, stream: int = EVAL_STREAM) -> np.random.Generator:
    """Generator of evaluation world ``index``: disjoint from every dataset run's stream."""
    seed, index, stream = check_seed("seed", seed), check_int("index", index, 0), check_int("stream", stream, 0)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stream, index))))


def eval_worlds(config: WorldConfig, n: int, seed: int, stream: int = EVAL_STREAM) -> list[GridWorld]:
    """``n`` fresh worlds for evaluation (or any use that must not reuse training worlds)."""
    return [generate_world(config, eval_rng(seed, i, stream)) for i in range(check_int("n", n, 0, MAX_RUNS))]


# ----------------------------------------------------------------------------- episodes

@dataclass(frozen=True)
class EvalConfig:
    """How episodes run and end."""

    backend: str = "grid"
    """A registered backend (:mod:`gridnav.backend`): ``grid`` is built in, a backend package
    registers its own on import."""
    diagonal: str = "free"
    """Diagonal rule of the grid backend and of the expert, unless the backend's spec sets the
    expert's (:attr:`expert_rule`)."""
    on_collision: str = "end"
    """``end`` the episode on a collision (the paper's simulator) or ``stay`` and go on."""
    loop_window: int = 5
    """The loop rule, for memoryless policies only (:func:`is_memoryless`): an arrival on a cell
    among the last this many positions (the start included) ends the episode as a loop (0
    disables). For a deterministic memoryless policy on the grid the same cell means the same
    observation and the same move, so a revisit is proof of an endless cycle (on a simulated backend,
    where readings carry noise and the body may sit off its cell centre, it is the paper's heuristic).
    A policy with memory (bug2, mapping, the GRU, the egomap model) or a random one may re-enter
    a cell on its way to the goal (backing out of a dead end), so for those the rule is off and
    the step cap ends wandering; :attr:`Episode.loop_window` records the window applied."""
    step_cap_factor: float = 3.0
    """Step cap = ceil(factor x the optimal path's number of moves)."""
    options: object = None
    """The backend's options, an instance of its spec's ``options`` type (None: its defaults)."""
    rays: int = 8
    """Range sensors the backend reads (gridnav.sensors.RAYS: 8, 16 or 32): observations hold
    sensor_0 .. sensor_{rays-1}."""
    trace: bool = True
    """Keep each step's sub-step trajectory and contacts in the episodes (recordings, video need
    them). Off, a backend with a batch of its own (``BackendSpec.batch``: physics) steps a
    lockstep group together, which records neither (the rest of the episode is the same)."""

    def __post_init__(self):
        spec = backend_spec(self.backend)
        if self.options is not None and (spec.options is None or not isinstance(self.options, spec.options)):
            want = "None" if spec.options is None else f"None or a {spec.options.__name__}"
            raise ConfigError("options", type(self.options).__name__, f"{want} for backend {self.backend}")
        check_choice("diagonal", self.diagonal, DIAGONAL_RULES)
        check_choice("on_collision", self.on_collision, ON_COLLISION)
        check_int("loop_window", self.loop_window, 0)
        check_number("step_cap_factor", self.step_cap_factor, 1.0)
        check_rays(self.rays)
        check_bool("trace", self.trace)

    @property
    def expert_rule(self) -> str:
        """The diagonal rule of the expert's optimum: the backend's own, else ``diagonal``."""
        return backend_spec(self.backend).diagonal or self.diagonal


@dataclass
class Episode:
    """One journey. Arrays are per step t (T steps) or per visited state (T + 1 states)."""

    world: GridWorld
    optimal_cost: float
    """Optimal path length from start to goal, world units (the SPL's l)."""
    optimal_moves: int
    deviation: float
    """Largest distance (cells) of an optimal path cell from the straight start-goal line."""
    cells: list = field(default_factory=list)
    """(T + 1) cells visited, the start first."""
    positions: list = field(default_factory=list)
    """(T + 1) agent centres, world units."""
    actions: list = field(default_factory=list)
    statuses: list = field(default_factory=list)
    """Per step: arrived / collision / timeout (the backend's outcome)."""
    optimal: list = field(default_factory=list)
    """Per step: bitmask of the optimal moves at the cell the move started from."""
    sensors: list = field(default_factory=list)
    """Per step: the backend's readings the policy saw (EvalConfig.rays of them)."""
    trajectory: list = field(default_factory=list)
    """Per step: (K, 2) sub-step centres (a continuous backend's; empty on the grid)."""
    contacts: list = field(default_factory=list)
    """Per step: the contacts the backend's outcome reported (its ``contacts``, each with
    ``point``, ``impulse`` and ``time``; empty on the grid)."""
    sim_time: list = field(default_factory=list)
    outcome: str = "timeout"
    path_length: float = 0.0
    """Distance travelled, world units (arrived moves only)."""
    final_cost_to_go: float = math.inf
    loop_window: int = 0
    """The loop rule the episode ran under: the window applied (0: none; see
    :attr:`EvalConfig.loop_window`)."""

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def success(self) -> bool:
        return self.outcome == "success"


def is_memoryless(policy) -> bool:
    """Whether ``policy`` declares itself memoryless (``memoryless = True``; see :class:`Policy`)."""
    return getattr(policy, "memoryless", False) is True


def loop_window_for(policy, config: EvalConfig) -> int:
    """The loop window applied to ``policy``'s episodes: ``config.loop_window`` for a memoryless
    policy, 0 (no loop rule) for any other."""
    return check_instance("config", config, EvalConfig).loop_window if is_memoryless(policy) else 0


def make_backend(world: GridWorld, config: EvalConfig, seed: int = 0, index: int = 0):
    """The backend named by ``config.backend`` for evaluation world ``index`` of ``seed``, from
    the registry of :mod:`gridnav.backend`."""
    world, config = check_instance("world", world, GridWorld), check_instance("config", config, EvalConfig)
    return _make_backend(config.backend, world, config, check_seed("seed", seed), check_int("index", index, 0))


def path_deviation(path, start, goal) -> float:
    """Largest perpendicular distance (cells) of the path's cells from the start-goal line."""
    p = check_real_array("path", path, (None, 2), "an (N, 2) array of cells, N >= 1", min_len=1)
    s = check_real_array("start", start, (2,), "an (x, y) cell")
    d = check_real_array("goal", goal, (2,), "an (x, y) cell") - s
    n = float(norm(d[0], d[1]))
    if n == 0:
        return 0.0
    return float(np.max(np.abs(d[0] * (p[:, 1] - s[1]) - d[1] * (p[:, 0] - s[0])) / n))


def deviation_bucket(dev: float) -> str:
    return DEVIATION_BUCKETS[int(check_number("dev", dev, 0.0) >= 2) + int(dev >= 4)]


def new_episode(world: GridWorld, rule: str) -> tuple[Episode, np.ndarray, np.ndarray]:
    path, cost = astar_with_cost(check_instance("world", world, GridWorld).occupancy, world.start, world.goal, rule)
    dist = distance_field(world.occupancy, world.goal, rule)
    ep = Episode(world, cost, len(path) - 1, path_deviation(path, world.start, world.goal))
    return ep, dist, optimal_moves(world.occupancy, world.goal, rule, dist)


def observe(backends, goals, rays: int = 8) -> dict[str, np.ndarray]:
    """The observation columns (sensor_0..sensor_{rays-1}, distance_to_goal, goal_direction,
    cell_x, cell_y) of each backend's agent (built with that many rays); goal features from its
    cell."""
    backends = check_items("backends", backends, Backend)
    goals = check_real_array("goals", goals, (len(backends), 2), "one (x, y) goal cell per backend", kinds="iu")
    return _observe(Singles(backends), range(len(backends)), goals, check_rays(rays))


def run_episodes(policy: Policy, worlds: Sequence[GridWorld], config: EvalConfig = EvalConfig(),
                 lockstep: bool = True, progress: Callable[[int, int], None] | None = None,
                 seed: int = 0, executor=None, first_index: int = 0) -> list[Episode]:
    """Drive ``policy`` from start toward goal in every world. ``lockstep`` steps all episodes
    together (one policy call per step); otherwise one episode at a time, one call per step
    (the slow reference that must give the same episodes). ``seed`` and the world's index
    (``first_index`` + its position in ``worlds``) are handed to the backend factory (a
    backend may derive its noise from them) and ``first_index`` to the policy (see :class:`Policy`).
    ``executor`` (:mod:`gridnav.parallel`, e.g. Ray) runs the worlds in chunks, each chunk in
    lockstep; the episodes are the same."""
    policy, worlds = check_policy("policy", policy), check_items("worlds", worlds, GridWorld)
    config, lockstep = check_instance("config", config, EvalConfig), check_bool("lockstep", lockstep)
    progress, seed = check_callable("progress", progress), check_seed("seed", seed)
    first_index = check_int("first_index", first_index, 0)
    if check_methods("executor", executor, ("imap",), "an executor (gridnav.parallel)", optional=True) is not None:
        return _run_chunks(policy, worlds, config, lockstep, progress, seed, executor, first_index)
    if getattr(policy, "continuous", False) is True:  # velocity commands: the backend's own loop
        drive = backend_spec(config.backend).drive
        if drive is None:
            raise ConfigError("backend", config.backend, "a backend that drives velocity commands (physics) for "
                              f"the continuous policy {policy.name!r}")
        episodes = drive(policy, worlds, config, seed, first_index)
        if progress is not None:
            progress(len(worlds), len(worlds))
        return episodes
    policy.reset(worlds, config.expert_rule, first_index)
    groups = [list(range(len(worlds)))] if lockstep else [[i] for i in range(len(worlds))]
    episodes: list[Episode | None] = [None] * len(worlds)
    done = 0
    for group in groups:
        for i, ep in zip(group, _run_group(policy, worlds, group, config, seed, first_index)):
            episodes[i] = ep
        done += len(group)
        if progress is not None:
            progress(done, len(worlds))
    return episodes  # type: ignore[return-value]


def _episodes_job(job) -> list[Episode]:
    """One chunk of worlds, run where an executor puts it. The backend's spec travels with it
    (unpickling its factory imports the backend's package), so a worker knows the backend even
    if nothing registered it there."""
    policy, worlds, config, lockstep, seed, first_index, spec = job
    ensure_registered(spec)
    return run_episodes(policy, worlds, config, lockstep, seed=seed, first_index=first_index)


def _run_chunks(policy, worlds, config, lockstep, progress, seed, executor, first_index) -> list[Episode]:
    spec = backend_spec(config.backend)
    bounds = chunk_bounds(len(worlds), executor.parallelism, minimum=32)
    jobs = [(policy, list(worlds[lo:hi]), config, lockstep, seed, first_index + lo, spec) for lo, hi in bounds]
    episodes: list[Episode] = []
    results = executor.imap(_episodes_job, jobs)
    try:
        for chunk in results:
            episodes.extend(chunk)
            if progress is not None:
                progress(len(episodes), len(worlds))
    finally:
        results.close()  # stopped early: cancels the chunks in flight
    return episodes


def _run_group(policy, worlds, ids, config, seed=0, first_index=0):
    eps, dists, masks, caps, recent = [], [], [], [], []
    window = loop_window_for(policy, config)
    spec = backend_spec(config.backend)
    make = spec.batch if spec.batch is not None and not config.trace else Singles.make
    batch = make([worlds[i] for i in ids], config, seed, [first_index + i for i in ids])
    for k, i in enumerate(ids):
        ep, dist, mask = new_episode(worlds[i], config.expert_rule)
        ep.loop_window = window
        ep.cells.append(batch.cell(k))
        ep.positions.append(batch.position(k))
        eps.append(ep)
        dists.append(dist)
        masks.append(mask)
        caps.append(math.ceil(config.step_cap_factor * ep.optimal_moves))
        recent.append([batch.cell(k)])
    active = list(range(len(ids)))
    while active:
        obs = _observe(batch, active, [eps[k].world.goal for k in active], config.rays)
        obs["optimal_moves"] = np.array([masks[k][eps[k].cells[-1][::-1]] for k in active], dtype=np.int64)
        actions = np.asarray(policy.act(obs, np.array([ids[k] for k in active], dtype=np.int64)))
        for row, k in enumerate(active):
            ep, a = eps[k], int(actions[row])
            ep.actions.append(a)
            ep.optimal.append(int(obs["optimal_moves"][row]))
            ep.sensors.append(np.array([obs[f"sensor_{i}"][row] for i in range(config.rays)]))
        outcomes = batch.step(active, [int(a) for a in actions])
        still = []
        for k, out in zip(active, outcomes):
            ep = eps[k]
            ep.statuses.append(out.status)
            ep.trajectory.append(out.trajectory)
            ep.contacts.append(tuple(getattr(out, "contacts", ())))
            ep.sim_time.append(out.sim_time)
            cell = batch.cell(k)
            ep.cells.append(cell)
            ep.positions.append(batch.position(k))
            end = None
            if out.status == "arrived":
                ep.path_length += float(STEP_LENGTH[ep.actions[-1]])
                if cell == tuple(ep.world.goal):
                    end = "success"
                elif window and cell in recent[k][-window:]:
                    end = "loop"
                recent[k].append(cell)
            elif out.status == "collision":
                if config.on_collision == "end":
                    end = "collision"
            else:
                end = "timeout"
            if end is None and ep.steps >= caps[k]:
                end = "timeout"
            if end is None:
                still.append(k)
            else:
                ep.outcome, ep.final_cost_to_go = end, float(dists[k][cell[1], cell[0]])
        active = still
    return eps


def _observe(batch, ks, goals, rays: int) -> dict[str, np.ndarray]:
    """:func:`observe` of the agents ``ks`` of a batch (:class:`gridnav.backend.Singles`)."""
    cells = np.array([batch.cell(k) for k in ks], dtype=np.int64).reshape(-1, 2)
    sens = batch.read_sensors(ks) if len(ks) else np.zeros((0, rays))
    g = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    distance, direction = goal_features(cells[:, 0], cells[:, 1], g[:, 0], g[:, 1])
    obs = {f"sensor_{i}": sens[:, i] for i in range(sens.shape[1])}
    obs.update(distance_to_goal=distance, goal_direction=direction, cell_x=cells[:, 0], cell_y=cells[:, 1])
    return obs


# ----------------------------------------------------------------------------- metrics

def episode_table(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """Per-episode arrays: success, spl, soft_spl, collision, loop, timeout, steps, deviation,
    loop_window (the loop rule applied)."""
    check_items("episodes", episodes, Episode)
    l = np.array([e.optimal_cost for e in episodes])
    p = np.array([e.path_length for e in episodes])
    s = np.array([e.success for e in episodes], dtype=float)
    eff = np.where(np.maximum(l, p) > 0, l / np.maximum(np.maximum(l, p), 1e-12), 1.0)
    d_end = np.array([e.final_cost_to_go for e in episodes])
    progress = np.clip(1.0 - np.where(np.isfinite(d_end), d_end, l) / np.maximum(l, 1e-12), 0.0, 1.0)
    return {
        "success": s,
        "spl": s * eff,
        "soft_spl": progress * eff,
        "collision": np.array([e.outcome == "collision" or "collision" in e.statuses for e in episodes], float),
        "loop": np.array([e.outcome == "loop" for e in episodes], float),
        "timeout": np.array([e.outcome == "timeout" for e in episodes], float),
        "steps": np.array([e.steps for e in episodes], float),
        "deviation": np.array([e.deviation for e in episodes]),
        "loop_window": np.array([e.loop_window for e in episodes], float),
    }


METRICS = {"success_rate": "success", "spl": "spl", "soft_spl": "soft_spl", "collision_rate": "collision",
           "loop_rate": "loop", "timeout_rate": "timeout", "mean_steps": "steps"}


def summarize(episodes: Sequence[Episode], n_boot: int = 1000, seed: int = 0) -> dict:
    """Metric means, 95% bootstrap intervals (resampling episodes) and the per-deviation-bucket
    success and SPL. Rates are fractions of episodes; SPL as in Anderson et al. 2018."""
    return summarize_table(episode_table(episodes), n_boot, seed)


MAX_BOOT = 1_000_000
"""The most bootstrap resamples :func:`summarize` draws."""
BOOT_BLOCK = 4_000_000
"""Bootstrap draws held at once (resampled indices, int64: 32 MB)."""


def summarize_table(t: dict[str, np.ndarray], n_boot: int = 1000, seed: int = 0) -> dict:
    """:func:`summarize` from an :func:`episode_table` (9 floats per episode): the bootstrap is
    drawn in blocks of resamples, with the same draws as one (n_boot, n) array; ``n_boot`` 0:
    no intervals (NaN)."""
    n_boot = check_int("n_boot", n_boot, 0, MAX_BOOT)
    t = check_columns("t", t, ("success", "deviation", *dict.fromkeys(METRICS.values())), ("loop_window",))
    n = len(t["success"])
    out: dict = {"episodes": n}
    rng = np.random.default_rng(check_seed("seed", seed))
    boots = {name: np.empty(n_boot) for name in METRICS}
    if n:
        rows = max(2, BOOT_BLOCK // n // 2 * 2)  # an even count of resamples per block
        for lo in range(0, n_boot, rows):
            idx = rng.integers(0, n, size=(min(rows, n_boot - lo), n))
            for name, col in METRICS.items():
                boots[name][lo:lo + len(idx)] = t[col][idx].mean(axis=1)
    for name, col in METRICS.items():
        out[name] = float(t[col].mean()) if n else math.nan
        b = boots[name] if n and n_boot else np.array([math.nan])
        out[name + "_ci"] = [float(np.percentile(b, 2.5)), float(np.percentile(b, 97.5))]
    buckets, dev = {}, t["deviation"]
    names = np.where(dev < 2, 0, np.where(dev < 4, 1, 2))  # as deviation_bucket
    for k, b in enumerate(DEVIATION_BUCKETS):
        sel = names == k
        buckets[b] = {"episodes": int(sel.sum()),
                      "success_rate": float(t["success"][sel].mean()) if sel.any() else math.nan,
                      "spl": float(t["spl"][sel].mean()) if sel.any() else math.nan}
    out["by_deviation"] = buckets
    if "loop_window" in t:  # the loop rule the episodes ran under (0: none)
        windows = sorted({int(w) for w in t["loop_window"]})
        out["loop_window"] = windows[0] if len(windows) == 1 else windows
    return out


EVAL_CHUNK_CELLS = 400_000
"""Worlds stepped together in :func:`evaluate`, in grid cells (1,000 worlds of 20 x 20)."""


def eval_chunk(world_config: WorldConfig, worlds: int) -> int:
    """Worlds per lockstep chunk: :data:`EVAL_CHUNK_CELLS` cells' worth (at least 1)."""
    size = check_instance("world_config", world_config, WorldConfig).size
    return max(1, min(check_int("worlds", worlds, 1, MAX_RUNS), EVAL_CHUNK_CELLS // (size * size)))


def evaluate(policy: Policy, world_config: WorldConfig = WorldConfig(), worlds: int = 1000, seed: int = 0,
             config: EvalConfig = EvalConfig(), progress=None,
             keep_episodes: bool = True, executor=None) -> tuple[dict, list[Episode]]:
    """Summary metrics and episodes of ``policy`` on ``worlds`` fresh evaluation worlds (world
    i from :func:`eval_rng`, so chunking cannot change them). Worlds are drawn and stepped in
    lockstep chunks of :func:`eval_chunk` worlds; with ``keep_episodes`` False only each
    episode's 9 summary values are kept (72 bytes a world) and the episode list is empty.
    ``executor``: each chunk's worlds run elsewhere in sub-chunks (see :func:`run_episodes`)."""
    policy, config = check_policy("policy", policy), check_instance("config", config, EvalConfig)
    progress, seed = check_callable("progress", progress), check_seed("seed", seed)
    if not check_bool("keep_episodes", keep_episodes):  # no sub-step trace read: a backend's batch may run the chunk
        config = replace(config, trace=False)
    chunk = eval_chunk(world_config, worlds)
    table: dict[str, list] = {}
    kept: list[Episode] = []
    for lo in range(0, worlds, chunk):
        ws = [generate_world(world_config, eval_rng(seed, i)) for i in range(lo, min(lo + chunk, worlds))]
        step = None if progress is None else (lambda d, _n, lo=lo: progress(lo + d, worlds))
        episodes = run_episodes(policy, ws, config, progress=step, seed=seed, executor=executor, first_index=lo)
        for k, v in episode_table(episodes).items():
            table.setdefault(k, []).append(v)
        if keep_episodes:
            kept += episodes
        del ws, episodes
        check_interrupt()
    t = {k: np.concatenate(v) for k, v in table.items()}
    return summarize_table(t, seed=seed), kept
