"""Many physics worlds stepped together: the engine of the physics vector environments.

**Layout: a persistent Space per world.** Every world lies in a pymunk Space of its own, at the
coordinates its scalar env's Space uses, with its static shapes inserted as
:class:`physics.PhysicsWorld` inserts them (the boxes of ``merged_boxes`` in order, then the
four edges) into an empty static tree, so every float pymunk computes is the scalar env's, bit
for bit. Worlds sharing one Space were measured and dropped, both ways:

- *tiled* (world i translated by whole multiples of size + 1): every coordinate is rounded at
  the ulp of the translated value (1e-11 apart after 12 simulated seconds); an agent that
  moved along a diagonal rests exactly on a lattice diagonal, where its diagonal rays pass
  through lattice corners, and there a 1e-15 difference moves a reading by a whole cell (seen
  within 30 random moves);
- *overlaid* (all at the same coordinates, kept apart by collision filters): exact until an
  agent touches two shapes at once (a diagonal move into a corner, common): pymunk solves the
  two contacts in the order its static tree lists them, and a tree holding many worlds lists
  them in another order than the world's own tree; the readings after the return were off by
  a cell as well (once in ~150 collisions). It also costs more per agent-step as it fills (the
  broad phase visits every world's boxes: 0.81 us at 64 worlds, 3.6 at 256).

Separate Spaces cost ~1.0 us per agent-step (random commands, contacts included) when
``cpSpaceStep`` is called directly, 0.7 from compiled code (:mod:`physics.spaceio`); pymunk's
``Space.step`` adds ~2 us of Python per call, which made them look 2.6x slower. A Space is
never rebuilt: a pool world keeps its Space (built on first use, kept for the envs that draw it
again), and a reset moves the agent there; with fresh worlds each env keeps one Space, whose
static shapes a reset swaps for the new world's (in the order above; the boxes are reused,
reshaped). The agents of envs playing the same pool world share its Space (they never touch
each other: the agent filter's mask leaves out the agent category), which keeps them exact:
pymunk meets each agent's contacts in the order of the same static tree.

**Agents.** One dynamic disc and one kinematic control body per env (:func:`physics.world.agent_bodies`).
A reset puts both at rest on the start cell's centre, into the world's Space, with joints as
new (:func:`physics.world.renew_joints`: a new PhysicsWorld's joints carry no accumulated
impulse), all through chipmunk's own calls (pymunk's Python around ``Space.add`` and a joint's
construction was a third of a reset). The 8 moves run all agents in lockstep, one control period at a time
(:func:`physics.lockstep.move_period`); a Space none of whose agents moves is not stepped, and
an agent whose move has ended is frozen until its next move: its joints leave the Space
(keeping their accumulated impulses, which warm-start its next move as in its own Space), its
velocity is kept here and zero in the Space, so steps taken for other agents in a shared Space
leave it exactly where it is (it rests on a cell centre, touching nothing).

**Batched I/O.** One read of every body's position and velocities in the Spaces just stepped,
one write of their velocities before the steps: pymunk.batch's body iterators run Space after
Space into one buffer (a read buffer and a write buffer, kept apart; :mod:`physics.spaceio`). One pair of contact
callbacks, installed on every Space, maps the agent's circle to its env and marks it
``touched`` (a contact begun, or for the 8 moves also the solver pushing on one, as
:class:`physics.contacts.ContactLog` counts them).

**Sensors.** A line ray without noise or range reads :func:`physics.raycast.cast_prepared` on
the envs' occupancy (the readings of the scalar env's segment queries); any other, the scalar
env's :class:`physics.sensors.RangeSensors` on the world's Space.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi, lib

from gridnav.directions import DX, DY
from gridnav.errors import ConfigError
from gridnav.sensors import ray_vectors
from gridnav.world import GridWorld

from .config import PhysicsConfig
from .geometry import AGENT_TYPE, box_shapes, edge_regions, edge_shapes, merged_boxes, reshape_box
from .lockstep import (ARRIVED, FORWARD, IDLE, drive_cells, drive_commands, gather_bodies, live_spaces, move_period,
                       scatter_bodies)
from .raycast import cast_prepared
from .sensors import RangeSensors
from .spaceio import BodyIO, step_spaces
from .world import MAX_DRIVE_STEPS, agent_bodies, control_joints, renew_joints

NOISE_BLOCK = 256
"""Standard normals drawn at once from an episode's actuation stream (even: two per command, so
a block never splits a command's pair; the stream is the episode's own, so drawing ahead changes
no draw)."""
MIN_CACHED = 1024
"""Pool worlds whose Space is kept: max(4 * num_envs, MIN_CACHED) (then the least recently
used Space no env plays is rebuilt for the next world)."""


class WorldSpace:
    """A world's pymunk Space: its static shapes inserted as PhysicsWorld inserts them, and the
    agents of the envs playing it. ``key``: the pool world it holds (None: fresh)."""

    def __init__(self, physics: PhysicsConfig, size: int, handlers: dict):
        self.space = space = pymunk.Space()
        space.collision_slop = physics.slop
        space.on_collision(AGENT_TYPE, None, **handlers)
        self.ptr = space._space
        self.edges = edge_shapes(space.static_body, size, size)
        self.regions = edge_regions(size, size)
        self.boxes: list[pymunk.Poly] = []
        self.table: dict = {}
        self.sensors: tuple | None = None
        self.key: int | None = None
        self.index = -1
        self._spare: list[pymunk.Poly] = []

    def build(self, rects: list, key: int | None = None) -> None:
        """The static shapes of a world with boxes ``rects`` (``merged_boxes`` order), into an
        empty static tree (no agent may be in the Space): the old ones leave, the boxes (reused
        ones reshaped) then the edges enter, as in a new PhysicsWorld."""
        space = self.space
        if self.table:
            space.remove(*self.boxes, *self.edges)
            self._spare.extend(self.boxes)
        k = min(len(self._spare), len(rects))
        boxes = [self._spare.pop() for _ in range(k)]
        for shape, r in zip(boxes, rects):
            reshape_box(shape, r)
        boxes.extend(box_shapes(space.static_body, rects[k:]))
        space.add(*boxes, *self.edges)
        self.boxes, self.key, self.sensors = boxes, key, None
        self.table = {shape: tuple(float(v) for v in r) for shape, r in zip(boxes, rects)}
        self.table.update(zip(self.edges, self.regions))

    def warm(self, dummy: tuple, point, h: float) -> None:
        """Let pymunk allocate what a Space allocates on first use (the dynamic tree's nodes and
        pairs, a contact buffer): a dummy agent (body, circle) at ``point``, a free cell's centre,
        one step, out again. Nothing of it stays: no contact, no joint."""
        body, circle = dummy
        body.position = point
        self.space.add(body, circle)
        lib.cpSpaceStep(self.ptr, h)
        self.space.remove(body, circle)


class BatchedSpace:
    """``num_envs`` agents over their worlds' Spaces (see the module docstring). ``store``: the
    worlds' arrays (a :class:`gridnav.envs.world_batch.WorldSlots`), env i's world in slot
    ``site[i]``; ``cells`` (N, 2) the agents' cells, ``pos`` (N, 2) their centres.
    ``discrete``: the 8-move controller (the contact rule counts pushes; a finished move
    freezes the agent), else velocity commands (:meth:`drive`). ``pooled``: the worlds are pool
    worlds, whose Spaces are kept by world index (else each env has a Space of its own)."""

    def __init__(self, physics: PhysicsConfig, num_envs: int, size: int, rays: int, store, discrete: bool,
                 pooled: bool):
        self.physics, self.num_envs, self.discrete, self.rays, self.store = physics, num_envs, discrete, rays, store
        self.size = size
        n = num_envs
        self.cells = np.zeros((n, 2), dtype=np.int64)
        self.site = np.arange(n)
        self.pos, self.vel, self.spin = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)
        self.touched = np.zeros(n, dtype=np.bool_)
        self.worlds: list[GridWorld | None] = [None] * n
        self._bodies = [agent_bodies(physics) for _ in range(n)]
        self._joints = [control_joints(control, body, physics) for body, _, control in self._bodies]
        self._attached = np.zeros(n, dtype=np.bool_)
        self._handlers = self._contact_handlers()
        ids = np.array([b.id for b, _, _ in self._bodies] + [c.id for _, _, c in self._bodies], dtype=np.uintp)
        order = np.argsort(ids)
        self._ids, self._codes = ids[order], np.arange(2 * n)[order]  # code i: agent i, n + i: its control body
        self._spaces: list[WorldSpace] = []
        self._home = np.full(n, -1, dtype=np.int64)
        self._cache: OrderedDict[int, WorldSpace] = OrderedDict()
        self._cap = max(4 * n, MIN_CACHED)
        room = self._cap if pooled else n
        self._users = np.zeros(room, dtype=np.int64)  # agents in each Space
        self._addr = np.zeros(room, dtype=np.uintp)  # each Space's address, for spaceio
        self._io = BodyIO(2 * n + room)  # every agent's two bodies, every Space's static body
        self._dirty = np.ones(room, dtype=np.bool_)  # a body entered or left it since its last read
        self._last = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._none = np.zeros(n, dtype=np.bool_)
        self._own = None if pooled else [self._new_space() for _ in range(n)]
        self._h, self._substeps = physics.substep_dt, physics.substeps
        self._noisy = physics.actuation_noise
        self._plain = physics.ray_radius == 0.0 and physics.sensor_range is None and physics.sensor_noise_std == 0.0
        self._ray_vec = ray_vectors(rays)
        self._noise = np.zeros((n, NOISE_BLOCK if self._noisy else 2))
        self._ptr = np.full(n, NOISE_BLOCK if self._noisy else 0, dtype=np.int64)
        self._actuation: list[np.random.Generator | None] = [None] * n
        self._cmd = np.zeros((n, 2))
        self._move = _MoveState(n)
        self._dummy = agent_bodies(physics)[:2]

    def _contact_handlers(self) -> dict:
        """The one pair of callbacks of every Space: the agent's circle (first, for the handler
        (AGENT_TYPE, any)) names its env."""
        index = {circle: i for i, (_, circle, _) in enumerate(self._bodies)}
        touched = self.touched

        def begin(arbiter, space, data):
            touched[index[arbiter.shapes[0]]] = True

        def post_solve(arbiter, space, data):
            if arbiter.total_impulse.length > 0.0:
                touched[index[arbiter.shapes[0]]] = True

        return {"begin": begin, "post_solve": post_solve if self.discrete else None}

    def _new_space(self) -> WorldSpace:
        ws = WorldSpace(self.physics, self.size, self._handlers)
        ws.index = len(self._spaces)
        self._addr[ws.index] = int(ffi.cast("uintptr_t", ws.ptr))
        self._spaces.append(ws)
        return ws

    @property
    def cached(self) -> int:
        """How many pool worlds' Spaces are kept."""
        return self._cap

    def prebuild(self, key: int, occ: np.ndarray) -> None:
        """Build pool world ``key``'s Space now (occupancy ``occ``)."""
        self._pool_space(key, occ)

    def _pool_space(self, key: int, occ: np.ndarray) -> WorldSpace:
        """The Space of pool world ``key`` (occupancy ``occ``): kept, or built now (in a new Space,
        or over the least recently used one no env plays)."""
        ws = self._cache.get(key)
        if ws is not None:
            self._cache.move_to_end(key)
            return ws
        new = len(self._cache) < self._cap
        if new:
            ws = self._new_space()
        else:
            old = next(k for k, s in self._cache.items() if self._users[s.index] == 0)
            ws = self._cache.pop(old)
        ws.build(merged_boxes(occ).tolist(), key)
        ws.occ = occ.copy()
        if new:
            x, y = (float(v) + 0.5 for v in self.store.start[key])
            ws.warm(self._dummy, (x, y), self._h)
        self._cache[key] = ws
        return ws

    # -- bodies ----------------------------------------------------------------
    def _read(self, key: np.ndarray, which: np.ndarray) -> None:
        """Read every body of the Spaces ``key`` (sorted indices): their record order (kept for
        :meth:`_write`), and the position and velocities of the agents ``which`` (a mask)."""
        if not key.size:
            return
        ids, f = self._io.read(self._addr, key)
        codes = np.empty(ids.shape[0], dtype=np.int64)
        scatter_bodies(ids, f, self._io.cols, self._ids, self._codes, which, self.pos, self.vel, self.spin, codes)
        self._last, self._dirty[key] = (key, codes), False

    def _write(self, key: np.ndarray, frozen: np.ndarray) -> None:
        """Every body's velocities into the Spaces ``key``: the agents' own (zero where ``frozen``),
        the control bodies' commands; in the record order of the last read (read again if a body
        entered or left one of them since, or if it read other Spaces)."""
        if not key.size:
            return
        last, codes = self._last
        if self._dirty[key].any() or not np.array_equal(key, last):
            self._read(key, self._none)
            codes = self._last[1]
        gather_bodies(codes, frozen, self.vel, self.spin, self._cmd, self._io.records(codes.shape[0]))
        self._io.write(self._addr, key)

    def _steps(self, key: np.ndarray, n: int) -> None:
        """``n`` pymunk steps of the Spaces ``key``: ``cpSpaceStep`` itself (pymunk's
        ``Space.step`` adds ~2 us of Python around it, for objects added or removed by callbacks
        during the step, which these callbacks never do)."""
        step_spaces(self._addr, key, self._h, n)

    def _live(self, which: np.ndarray) -> np.ndarray:
        """The Spaces (sorted indices) of the agents ``which``."""
        return live_spaces(self._home, which, len(self._spaces))

    def _attach(self, i: int, on: bool) -> None:
        if self._attached[i] != on:
            ptr = self._spaces[self._home[i]].ptr
            for joint in self._joints[i]:
                (lib.cpSpaceAddConstraint if on else lib.cpSpaceRemoveConstraint)(ptr, joint._constraint)
            self._attached[i] = on

    def _enter(self, i: int, ws: WorldSpace) -> None:
        """Agent i's bodies, circle and (for velocity commands) joints into ``ws``, in the order
        ``Space.add(body, circle, control, pivot, gear)`` adds them, through chipmunk itself: the
        agents' objects never pass through pymunk's Space bookkeeping (~5 us of Python per
        object), which nothing here reads (contact callbacks and queries find a shape by its own
        handle)."""
        body, circle, control = self._bodies[i]
        ptr = ws.ptr
        lib.cpSpaceAddBody(ptr, body._body)
        lib.cpSpaceAddBody(ptr, control._body)
        lib.cpSpaceAddShape(ptr, circle._shape)
        self._home[i] = ws.index
        self._attached[i] = False
        self._attach(i, not self.discrete)

    def _leave(self, i: int) -> None:
        """Agent i out of its Space, in the order ``Space.remove(body, circle, control, pivot,
        gear)`` removes them (the joints only if attached)."""
        body, circle, control = self._bodies[i]
        ptr = self._spaces[self._home[i]].ptr
        lib.cpSpaceRemoveBody(ptr, body._body)
        lib.cpSpaceRemoveShape(ptr, circle._shape)
        lib.cpSpaceRemoveBody(ptr, control._body)
        self._attach(i, False)

    def _place(self, i: int, x: int, y: int) -> None:
        """Agent i at rest on the centre of cell (x, y): ``PhysicsWorld._place``, through the
        chipmunk setters pymunk's properties call."""
        body, _, control = self._bodies[i]
        p = (x + 0.5, y + 0.5)
        for b in (body._body, control._body):
            lib.cpBodySetPosition(b, p)
            lib.cpBodySetVelocity(b, (0.0, 0.0))
            lib.cpBodySetAngularVelocity(b, 0.0)
            lib.cpBodySetAngle(b, 0.0)
        if self._home[i] >= 0:
            lib.cpSpaceReindexShapesForBody(self._spaces[self._home[i]].ptr, body._body)
        self.pos[i] = (x + 0.5, y + 0.5)
        self.vel[i] = 0.0
        self.spin[i] = 0.0

    # -- episodes --------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(N, 2) agent centres, world units."""
        return self.pos.copy()

    def start(self, i: int, slot: int, world: GridWorld | None = None,
              actuation: np.random.Generator | None = None) -> None:
        """Env i begins an episode in the world of ``store`` slot ``slot`` (pooled: the pool
        world of that index, whose Space is kept; else a fresh world, into env i's own Space);
        ``world`` its GridWorld if at hand, ``actuation`` its actuation noise stream. The agent
        leaves its last Space and enters the world's at rest on the start cell's centre with new
        joints (left out, frozen, for the 8 moves until the first move)."""
        if self._home[i] >= 0:
            old = self._home[i]
            self._leave(i)
            self._users[old] -= 1
            self._dirty[old] = True
        occ = self.store.occ[slot]
        if self._own is not None:
            ws = self._own[i]
            ws.build(merged_boxes(occ).tolist())
            ws.occ = occ
        else:
            ws = self._pool_space(slot, occ)
        self.site[i] = slot
        x, y = self.store.start[slot].tolist()
        self._home[i] = -1
        self._place(i, x, y)
        renew_joints(*self._joints[i], self.physics)
        self._enter(i, ws)
        self._users[ws.index] += 1
        self._dirty[ws.index] = True
        self.cells[i] = (x, y)
        self.worlds[i] = world
        self._actuation[i] = actuation
        self._ptr[i] = NOISE_BLOCK if self._noisy else 0

    def world(self, i: int) -> GridWorld:
        """Env i's GridWorld (built from the store when none was given)."""
        if self.worlds[i] is None:
            st, s = self.store, self.site[i]
            self.worlds[i] = GridWorld(st.occ[s].copy(), (int(st.start[s, 0]), int(st.start[s, 1])),
                                       (int(st.goal[s, 0]), int(st.goal[s, 1])))
        return self.worlds[i]

    def _draw_noise(self, which) -> None:
        """Refill the actuation normals of the agents ``which`` that used up their block."""
        if self._noisy:
            for i in np.flatnonzero(which & (self._ptr >= NOISE_BLOCK)):
                self._noise[i] = self._actuation[i].normal(0.0, 1.0, NOISE_BLOCK)
                self._ptr[i] = 0

    # -- commands --------------------------------------------------------------
    def drive(self, velocity: np.ndarray, moving: np.ndarray, seconds: float) -> np.ndarray:
        """``PhysicsWorld.drive(velocity[i], seconds)`` for every moving agent at once (the others
        rest); returns ``touched`` (a contact began during the command) and updates ``cells``."""
        n = max(1, round(seconds / self._h))
        if n > MAX_DRIVE_STEPS:
            raise ConfigError("seconds", seconds, f"at most {MAX_DRIVE_STEPS} pymunk steps of {self._h:g} s")
        p = self.physics
        self._draw_noise(moving)
        drive_commands(moving, np.ascontiguousarray(velocity, dtype=np.float64),
                       (p.max_speed, self._noisy, p.speed_noise_std, p.heading_noise_std),
                       self._noise, self._ptr, self._cmd)
        self.touched[:] = False
        live = self._live(moving)
        self._write(live, self._none)
        self._steps(live, n)
        self._read(live, moving)
        drive_cells(self.store.occ, self.site, self.pos, self.cells)
        return self.touched.copy()

    def move(self, actions: np.ndarray, moving: np.ndarray):
        """``PhysicsWorld.step(actions[i])`` for every moving agent, in lockstep (see the module
        docstring). Returns (status, periods): how each move ended (``lockstep.ARRIVED`` ...) and
        its control periods, the placement after a failed return counted as one (``sim_time =
        periods * dt``); updates ``cells``."""
        m, p = self._move, self.physics
        m.begin(moving, self.cells, actions)
        for i in np.flatnonzero(moving):
            self._attach(i, True)
        self.touched[:] = False
        params = (max(1, math.floor(p.step_timeout / p.dt + 1e-9)), p.settle_tolerance, p.settle_speed,
                  p.max_speed, p.max_accel, 1.0 / (2.0 * p.dt), self._noisy, p.speed_noise_std,
                  p.heading_noise_std, 2.0)
        while True:
            self._draw_noise(m.phase != IDLE)
            move_period(m.phase, m.stepping, self.touched, m.n_fwd, m.n_ret, m.status, m.placed,
                        self.pos, self.vel, m.target, m.home, params, self._noise, self._ptr, self._cmd, m.done)
            done = np.flatnonzero(m.done)
            if done.size:  # frozen: out of the joints where its Space still steps for others
                busy = np.bincount(self._home[m.phase != IDLE], minlength=len(self._spaces))[self._home[done]] > 0
                for i in done[busy]:
                    self._attach(i, False)
                for i in done[m.placed[done]]:
                    self._place(i, *(int(v) for v in self.cells[i]))
            if not m.stepping.any():
                break
            live = self._live(m.stepping)
            self._write(live, m.phase == IDLE)
            self._steps(live, self._substeps)
            self._read(live, m.stepping)
        arrived = moving & (m.status == ARRIVED)
        self.cells[arrived] += m.step[arrived]
        return m.status.copy(), m.n_fwd + m.n_ret + m.placed

    def readings(self, rngs, idx: np.ndarray) -> np.ndarray:
        """(len(idx), rays) sensor readings at the centres of agents ``idx`` (``rngs[i]``: env i's
        sensor noise stream, or None without noise)."""
        if self._plain:  # a line ray without noise or range: the exact caster, on the occupancy
            out = np.empty((len(idx), self.rays))
            cast_prepared(self.store.occ, self.site[idx], self.pos[idx], self._ray_vec, out)
            return out
        out = np.empty((len(idx), self.rays))
        for j, i in enumerate(np.asarray(idx).tolist()):
            ws = self._spaces[self._home[i]]
            if ws.sensors is None:
                point = _Point()
                ws.sensors = (RangeSensors(ws.space, ws.table, ws.occ, self.physics, point, None, self.rays), point)
            sensors, point = ws.sensors
            point.position = pymunk.Vec2d(float(self.pos[i, 0]), float(self.pos[i, 1]))
            out[j] = sensors.read_sensors(None, rngs[i])[0]
        return out


class _Point:
    """A stand-in agent body for RangeSensors: only its ``position`` is read."""

    __slots__ = ("position",)


class _MoveState:
    """The per-agent state of a lockstep move (:func:`physics.lockstep.move_period`)."""

    def __init__(self, n: int):
        self.phase = np.zeros(n, dtype=np.int64)
        self.stepping = np.zeros(n, dtype=np.bool_)
        self.n_fwd = np.zeros(n, dtype=np.int64)
        self.n_ret = np.zeros(n, dtype=np.int64)
        self.status = np.zeros(n, dtype=np.int64)
        self.placed = np.zeros(n, dtype=np.bool_)
        self.done = np.zeros(n, dtype=np.bool_)
        self.target = np.zeros((n, 2))
        self.home = np.zeros((n, 2))
        self.step = np.zeros((n, 2), dtype=np.int64)

    def begin(self, moving, cells, actions) -> None:
        self.phase[:] = np.where(moving, FORWARD, IDLE)
        self.stepping[:] = False
        self.n_fwd[:] = 0
        self.n_ret[:] = 0
        self.status[:] = -1
        self.placed[:] = False
        self.step[:] = np.stack([DX[actions], DY[actions]], axis=1)
        self.home[:] = cells + 0.5
        self.target[:] = self.home + self.step
