"""The rollout backend interface, and its exact grid implementation.

A backend holds one world and an agent in it: ``reset(cell)`` puts the agent on a cell centre,
``step(action)`` tries one of the 8 moves and reports an :class:`Outcome`, ``cell`` and
``position`` say where the agent is, ``read_sensors(points)`` gives range readings in the grid's
unit (free cells). Evaluation, recording and video take any backend, so "grid vs physics" is
one argument.

Backends are reached by name through a registry: :func:`register_backend` stores a
:class:`BackendSpec` (its factory, called as ``factory(world, config, seed, index) -> Backend``
with ``config`` an :class:`gridnav.evaluate.EvalConfig`, ``seed`` the evaluation seed and
``index`` the world's index, so a backend can derive its own random streams from them; the
diagonal rule its expert needs; the type of options it takes), and :func:`make_backend` calls
it. "grid" is built in; a backend package registers its own on import. The core never imports
a backend package itself, nor names one (docs/design.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from .directions import DX, DY, rule_code
from .errors import ConfigError
from .expert import legal
from .sensors import check_rays, grid_sensors
from .world import GridWorld

STATUSES = ("arrived", "collision", "timeout")


@dataclass(frozen=True)
class Outcome:
    """What one ``step`` did."""

    status: str
    """``arrived`` (the agent is on the target cell centre), ``collision`` (it touched something
    and was put back on the cell it left) or ``timeout`` (it did not arrive in time)."""
    cell: tuple[int, int]
    """The agent's cell after the step."""
    contact: tuple[float, float] | None = None
    """Where the collision happened, in world units (None unless status is collision)."""
    hit: object = None
    """What was hit: the blocked (x, y) cell or ``"boundary"`` on the grid; the pymunk Shape in
    physics (None unless status is collision)."""
    sim_time: float = 0.0
    """Simulated seconds the step took (0 on the grid)."""
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2) agent centres visited during the step, world units (physics sub-steps)."""


@runtime_checkable
class Backend(Protocol):
    world: GridWorld

    def reset(self, cell) -> None: ...

    def step(self, action: int) -> Outcome: ...

    @property
    def cell(self) -> tuple[int, int]: ...

    @property
    def position(self) -> tuple[float, float]: ...

    def read_sensors(self, points=None) -> np.ndarray: ...


def cell_centre(cell) -> tuple[float, float]:
    """World coordinates of a cell's centre."""
    return float(cell[0]) + 0.5, float(cell[1]) + 0.5


class GridBackend:
    """The exact grid: a move succeeds when it is legal under ``diagonal``, else it collides and
    the agent stays. Positions are cell centres; sensors are :func:`grid_sensors` (as floats)
    with ``rays`` rays (8, 16 or 32)."""

    def __init__(self, world: GridWorld, diagonal: str = "free", rays: int = 8):
        self.world = world
        self.diagonal = diagonal
        self.rays = check_rays(rays)
        self._rule = rule_code(diagonal)
        self._cell = tuple(world.start)

    def reset(self, cell=None) -> None:
        cell = self.world.start if cell is None else cell
        x, y = int(cell[0]), int(cell[1])
        occ = self.world.occupancy
        if not (0 <= x < occ.shape[1] and 0 <= y < occ.shape[0]) or occ[y, x]:
            raise ConfigError("cell", (x, y), "a free cell inside the grid")
        self._cell = (x, y)

    @property
    def cell(self) -> tuple[int, int]:
        return self._cell

    @property
    def position(self) -> tuple[float, float]:
        return cell_centre(self._cell)

    def step(self, action: int) -> Outcome:
        if not 0 <= int(action) < 8:
            raise ConfigError("action", action, "an integer in [0, 7]")
        x, y = self._cell
        dx, dy = int(DX[action]), int(DY[action])
        nx, ny = x + dx, y + dy
        occ = self.world.occupancy
        h, w = occ.shape
        hit: object = None
        if not legal(occ, x, y, int(action), self._rule):  # the expert's move rule, the one place it lives
            if not (0 <= nx < w and 0 <= ny < h):
                hit = "boundary"
            elif occ[ny, nx]:
                hit = (nx, ny)
            else:  # a corner cut under no-corner-cut
                hit = (nx, y) if occ[y, nx] else (x, ny)
        if hit is not None:
            cx, cy = cell_centre((x, y))
            contact = (cx + 0.5 * dx, cy + 0.5 * dy)
            return Outcome("collision", (x, y), contact, hit)
        self._cell = (nx, ny)
        return Outcome("arrived", (nx, ny))

    def read_sensors(self, points=None) -> np.ndarray:
        """(N, rays) readings at the given cells (default: the agent's cell)."""
        cells = np.array([self._cell]) if points is None else np.floor(np.asarray(points, dtype=float)).astype(np.int64)
        return grid_sensors(self.world.occupancy, cells.reshape(-1, 2), self.rays).astype(np.float64)


# ----------------------------------------------------------------------------- registry

BackendFactory = Callable[[GridWorld, object, int, int], Backend]
"""``factory(world, config, seed, index) -> Backend``; ``config`` is an EvalConfig."""


@dataclass(frozen=True)
class BackendSpec:
    """What the core knows of a registered backend, so that it names none."""

    name: str
    factory: BackendFactory
    diagonal: str | None = None
    """The diagonal rule its expert's optimum and labels use (None: the EvalConfig's own)."""
    options: type | None = None
    """The type of ``EvalConfig.options`` it accepts (None: it takes no options)."""
    drive: Callable | None = None
    """Its closed loop for velocity-command policies (``policy.continuous``): ``drive(policy,
    worlds, config, seed, first_index) -> list[Episode]`` (None: it takes the 8 moves only)."""
    batch: Callable | None = None
    """Its episodes stepped together: ``batch(worlds, config, seed, indices) -> Batch`` (see
    :class:`Singles`, the protocol, which steps one backend per world), used by the
    evaluation's lockstep loop when ``config.trace`` is off; None: one backend per world."""


_SPECS: dict[str, BackendSpec] = {}


def register_backend(name: str, factory: BackendFactory, *, diagonal: str | None = None,
                     options: type | None = None, drive: Callable | None = None,
                     batch: Callable | None = None) -> BackendSpec:
    """Make ``make_backend(name, ...)`` call ``factory`` (see :class:`BackendSpec` for the
    rest). Registering a name again replaces its spec (so re-importing a backend package is
    harmless)."""
    if not isinstance(name, str) or not name:
        raise ConfigError("name", name, "a non-empty string")
    if not callable(factory):
        raise ConfigError("factory", factory, "a callable (world, config, seed, index) -> Backend")
    if diagonal is not None:
        rule_code(diagonal)
    if options is not None and not isinstance(options, type):
        raise ConfigError("options", options, "None or a type")
    if drive is not None and not callable(drive):
        raise ConfigError("drive", drive, "None or a callable (policy, worlds, config, seed, first_index) -> episodes")
    if batch is not None and not callable(batch):
        raise ConfigError("batch", batch, "None or a callable (worlds, config, seed, indices) -> a batch")
    spec = _SPECS[name] = BackendSpec(name, factory, diagonal, options, drive, batch)
    return spec


def ensure_registered(spec: BackendSpec) -> None:
    """Register ``spec`` unless its name is registered already (a worker process that received
    it with its work)."""
    if spec.name not in _SPECS:
        register_backend(spec.name, spec.factory, diagonal=spec.diagonal, options=spec.options, drive=spec.drive,
                         batch=spec.batch)


def backend_names() -> tuple[str, ...]:
    """The registered backend names, in registration order ("grid" first)."""
    return tuple(_SPECS)


def backend_spec(name: str) -> BackendSpec:
    """The spec registered as ``name`` (ConfigError naming the registered ones otherwise)."""
    spec = _SPECS.get(name) if isinstance(name, str) else None
    if spec is None:
        raise ConfigError("backend", name, "a registered backend: " + ", ".join(_SPECS)
                          + " (a backend package registers its own when imported)")
    return spec


def make_backend(name: str, world: GridWorld, config, seed: int = 0, index: int = 0) -> Backend:
    """A new backend ``name`` holding ``world``, built by its registered factory."""
    return backend_spec(name).factory(world, config, seed, index)


class Singles:
    """A group of episodes, one backend each: what the evaluation's lockstep loop steps. A
    backend's own batch (``BackendSpec.batch``) has the same methods; ``ks`` are positions in
    the group."""

    def __init__(self, backends):
        self.backends = list(backends)

    @classmethod
    def make(cls, worlds, config, seed: int, indices) -> "Singles":
        """``make_backend`` for world ``indices[k]`` of ``seed`` (``worlds[k]``), each agent on
        its start."""
        group = cls(make_backend(config.backend, w, config, seed, int(i)) for w, i in zip(worlds, indices))
        for b, w in zip(group.backends, worlds):
            b.reset(w.start)
        return group

    def cell(self, k: int) -> tuple[int, int]:
        return tuple(self.backends[k].cell)

    def position(self, k: int) -> tuple[float, float]:
        return tuple(self.backends[k].position)

    def read_sensors(self, ks) -> np.ndarray:
        """(len(ks), rays) readings at the agents of ``ks``."""
        return np.vstack([self.backends[k].read_sensors() for k in ks])

    def step(self, ks, actions) -> list[Outcome]:
        """One move of each agent of ``ks`` (``actions[j]`` for ``ks[j]``)."""
        return [self.backends[k].step(int(a)) for k, a in zip(ks, actions)]


def _grid_factory(world: GridWorld, config, seed: int, index: int) -> GridBackend:
    return GridBackend(world, config.diagonal, config.rays)


register_backend("grid", _grid_factory)
