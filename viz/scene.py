"""What recordings and videos show, computed once per episode: obstacle classes, colours,
both backends' rays at every visited state, and the agent's motion in time.

Units are world units (one cell = 1), times are seconds. An episode of T steps has T + 1
states (the start, then the position after each move); state ``s < T`` is where move ``s``
was chosen from, so its grid readings are the ones the policy saw on the grid backend.

* **Inflated maps** (gridnav.inflation.InflatedWorld): the obstacles drawn are the raw map's
  (``obstacles``); the cells the inflation adds (blocked for the centre in ``occupancy``, free
  in the raw map) are drawn apart, in :data:`COLORS` ``inflated``; the grid rays read
  ``occupancy``, what the grid backend reads.
* **Wall cells**: a blocked cell that lies in a straight horizontal or vertical run of at
  least :data:`WALL_RUN` blocked cells (the generator's shortest wall is 3); every other
  blocked cell is a single obstacle.
* **Grid rays** start at the centre of the agent's cell; ray ``i`` with reading ``n`` ends
  ``(n + 0.5)`` move lengths along direction ``i``: on the face (orthogonal) or the corner
  (diagonal) of the cell that stopped it, or on the world's edge.
* **Physics rays** start at the agent's centre and end where the pymunk segment query hit
  (``physics.PhysicsWorld``); their reading is in the grid's unit (free cells).
* **Disagreement**: a ray whose grid and physics readings differ by more than
  ``disagree_tol`` cells (default :data:`DISAGREE_TOL`).
* **Trail**: the continuous path (physics: the outcomes' trajectories, one point per control
  period, the return after a collision included), not the cell centres.
* **Contacts**: where pymunk reported the agent touching an obstacle or an edge, with the
  impulse its solver applied.
* **Time**: ``sim_time`` is the physics clock. The grid has no clock, so on the grid backend a
  move is given a nominal duration of its length / :data:`GRID_SPEED`, the agent glides along
  the straight line, and a collision is shown as a bump toward the contact and back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import physics
from gridnav.directions import DX, DY, NAMES, STEP_LENGTH
from gridnav.sensors import grid_sensors, lattice_rays

WALL_RUN = 3
"""Blocked cells in a straight run at least this long are drawn as wall."""
DISAGREE_TOL = 0.5
"""Grid and physics readings further apart than this (cells) count as disagreeing."""
GRID_SPEED = 2.0
"""Nominal agent speed on the grid backend, world units per second."""
GRID_SUBSTEPS = 8
"""Interpolated positions per move on the grid backend."""

DIRS = np.stack([DX, DY], axis=1).astype(np.float64)
"""(8, 2) move vectors (x east, y north); the diagonal ones have length sqrt(2)."""

# Colours, RGB. Video code converts them to BGR.
COLORS = {
    "background": (246, 246, 243),
    "floor": (232, 230, 222),
    "grid": (200, 197, 188),
    "border": (120, 116, 108),
    "rim": (168, 163, 152),          # the low fence along the world's edge (3D view)
    "obstacle": (72, 112, 168),      # single obstacles: steel blue
    "wall": (168, 84, 58),           # walls: brick
    "inflated": (168, 183, 200),     # an inflated map's added cells: the obstacle blue, lightened
    "start": (46, 160, 76),
    "goal": (236, 176, 24),
    "agent": (122, 62, 178),         # purple
    "trail": (122, 62, 178),
    "expert": (30, 110, 230),
    "disagree": (0, 220, 255),       # cyan: rays whose two readings differ
    "contact": (230, 40, 40),        # red: where the agent touched something (physics)
    "text": (250, 250, 250),
    "panel": (30, 30, 34),
}

SENSOR_COLORS = [
    (230, 25, 75), (245, 130, 48), (210, 180, 20), (60, 180, 75),
    (0, 130, 200), (70, 60, 200), (145, 30, 180), (240, 50, 230),
]
"""One colour per direction N..NW for the per-sensor plots."""


def bgr(rgb) -> tuple[int, int, int]:
    """An RGB colour as OpenCV's (b, g, r) ints."""
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


def reading_colors(readings, max_reading: float = 8.0) -> np.ndarray:
    """RGB uint8 colour of each reading: red (0, touching) through yellow to green (>= max)."""
    t = np.clip(np.asarray(readings, dtype=np.float64) / max_reading, 0.0, 1.0)[..., None]
    red, yellow, green = np.array([215, 48, 39.0]), np.array([240, 200, 40.0]), np.array([30, 150, 80.0])
    lo = red + (yellow - red) * np.clip(2 * t, 0, 1)
    out = np.where(t < 0.5, lo, yellow + (green - yellow) * np.clip(2 * t - 1, 0, 1))
    return np.rint(out).astype(np.uint8)


def wall_mask(occupancy: np.ndarray, run: int = WALL_RUN) -> np.ndarray:
    """True at blocked cells in a straight horizontal or vertical run of >= ``run`` cells."""
    occ = np.asarray(occupancy, dtype=bool)
    out = np.zeros_like(occ)
    for grid, res in ((occ, out), (occ.T, out.T)):
        for r in range(grid.shape[0]):
            row = np.concatenate(([False], grid[r], [False])).astype(np.int8)
            d = np.diff(row)
            starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
            for a, b in zip(starts, ends):
                if b - a >= run:
                    res[r, a:b] = True
    return out


def blocked_cells(occupancy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N, 2) blocked (x, y) cells, (N,) bool is-wall), row-major order."""
    ys, xs = np.nonzero(occupancy)
    return np.stack([xs, ys], axis=1), wall_mask(occupancy)[ys, xs]


def raw_obstacles(world) -> np.ndarray:
    """The obstacles a world's map holds: an inflated world's raw ``obstacles``
    (gridnav.inflation.InflatedWorld), else its ``occupancy``."""
    raw = getattr(world, "obstacles", None)
    return world.occupancy if raw is None else raw


def inflated_cells(world) -> np.ndarray:
    """(K, 2) (x, y) cells, row-major, that an inflated world blocks for the agent's centre
    (``occupancy``) although its raw map has them free (``obstacles``); none for other worlds."""
    raw = getattr(world, "obstacles", None)
    if raw is None:
        return np.zeros((0, 2), dtype=np.int64)
    ys, xs = np.nonzero(world.occupancy & ~raw)
    return np.stack([xs, ys], axis=1).astype(np.int64)


@dataclass
class RaySet:
    """Eight rays at each of S states."""

    origins: np.ndarray
    """(S, 2) where the rays start."""
    readings: np.ndarray
    """(S, 8) readings in free cells."""
    ends: np.ndarray
    """(S, 8, 2) where each ray stopped (obstacle face or world edge)."""


def grid_rays(occupancy: np.ndarray, cells) -> RaySet:
    """Grid sensor rays from the centres of ``cells`` ((S, 2) integer (x, y))."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    readings = grid_sensors(occupancy, cells).astype(np.float64)
    origins = cells + 0.5
    ends = origins[:, None, :] + (readings + 0.5)[:, :, None] * DIRS[None, :, :]
    return RaySet(origins, readings, ends)


_TWIN: list = []
"""The last pymunk twin built for rays, [(occupancy, config, PhysicsWorld)]: the episodes of a map
share one occupancy, whose static boxes take about a second to build at 400 x 300 cells."""


def _twin(world, cfg):
    """A physics.PhysicsWorld of ``world``'s occupancy under ``cfg`` for casting rays from given
    points (its agent, start and goal play no part): the last one, if its occupancy and config
    are the same."""
    grids = (world.occupancy, raw_obstacles(world))  # where the centre may stand, what the boxes are built of
    same = lambda o, g: o.shape == g.shape and (o is g or np.array_equal(o, g))  # noqa: E731
    if _TWIN:
        os_, c, pw = _TWIN[0]
        if c == cfg and all(same(o, g) for o, g in zip(os_, grids)):
            return pw
    sensor_rng, actuation_rng = physics.noise_streams(0, 0)
    pw = physics.PhysicsWorld(world, cfg, rng=sensor_rng, actuation_rng=actuation_rng)
    _TWIN[:] = [(grids, cfg, pw)]
    return pw


def physics_rays(world, positions, physics_config=None, seen=None) -> RaySet:
    """Physics sensor rays from ``positions`` ((S, 2) world units), cast in the pymunk twin
    (``physics.PhysicsWorld.sensor_rays``). ``seen`` ((K, 8), K <= S) replaces the readings of
    the first K states by the ones an episode recorded (with sensor noise they are the draws
    the policy acted on); their ends then lie ``reading + 0.5`` move lengths along each ray."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    cfg = physics_config if physics_config is not None else physics.PhysicsConfig()
    sensor_rng, _ = physics.noise_streams(0, 0)  # only the ray geometry is used
    rays = _twin(world, cfg).sensor_rays(positions, rng=sensor_rng)
    readings = np.asarray(rays.readings, dtype=np.float64).reshape(-1, 8).copy()
    ends = np.asarray(rays.hit_points, dtype=np.float64).reshape(-1, 8, 2).copy()
    if seen is not None and len(seen):
        seen = np.asarray(seen, dtype=np.float64)
        seen = seen.reshape(len(seen), -1)[:, lattice_rays(seen.size // len(seen))]  # 16/32 rays: draws the 8 lattice ones
        k = len(seen)
        readings[:k] = seen
        ends[:k] = positions[:k, None, :] + (seen + 0.5)[:, :, None] * DIRS[None]
    return RaySet(positions.copy(), readings, ends)


def agent_radius(physics_config=None) -> float:
    """The agent's radius, world units: its physics config's, else the physics default (also
    the sphere drawn for a grid episode)."""
    cfg = physics_config if physics_config is not None else physics.PhysicsConfig()
    return float(cfg.agent_radius)


@dataclass
class Track:
    """One episode prepared for drawing and logging."""

    episode: object
    """The gridnav.evaluate.Episode."""
    backend: str
    """``grid`` or ``physics``: where the episode ran."""
    radius: float
    """Agent radius, world units."""
    positions: np.ndarray
    """(S, 2) agent centre at each state."""
    cells: np.ndarray
    """(S, 2) agent cell at each state."""
    times: np.ndarray
    """(S,) sim_time at each state, seconds from the episode's start."""
    sub_positions: np.ndarray
    """(M, 2) agent centres between states (physics sub-steps, or the grid's glide)."""
    sub_times: np.ndarray
    """(M,) their times."""
    sub_step: np.ndarray
    """(M,) the move each sub-position belongs to."""
    grid: RaySet
    physics: RaySet | None
    disagree: np.ndarray
    """(S, 8) True where the two ray sets disagree (all False without physics rays)."""
    expert_path: np.ndarray
    """(P, 2) cells of the expert's A* path from start to goal."""
    obstacles: np.ndarray
    """(N, 2) blocked cells."""
    is_wall: np.ndarray
    """(N,) True for wall cells."""
    trail: np.ndarray | None = None
    """(P, 2) the agent's continuous path: the start, then every point the agent passed through
    (physics: each step's trajectory after its first point, one per control period, the return
    after a collision included; the grid: the glide). None: the states' centres."""
    trail_end: np.ndarray | None = None
    """(S,) index into ``trail`` of the point where state s is reached."""
    contacts: np.ndarray | None = None
    """(C, 2) where the agent touched an obstacle or an edge (physics contacts), world units."""
    contact_impulse: np.ndarray | None = None
    """(C,) the impulse the solver applied over each contact, mass * cells / s."""
    contact_time: np.ndarray | None = None
    """(C,) when each contact began, seconds from the episode's start."""
    contact_step: np.ndarray | None = None
    """(C,) the move during which each contact began."""
    inflated: np.ndarray | None = None
    """(K, 2) cells of an inflated map blocked for the centre but free in the raw map
    (:func:`inflated_cells`; ``obstacles`` then holds the raw map's cells). None: none."""

    def __post_init__(self):
        if self.trail is None:
            self.trail = np.asarray(self.positions, dtype=np.float64).reshape(-1, 2)
            self.trail_end = np.arange(len(self.trail))
        if self.contacts is None:
            self.contacts = np.zeros((0, 2))
            self.contact_impulse = np.zeros(0)
            self.contact_time = np.zeros(0)
            self.contact_step = np.zeros(0, np.int64)
        if self.inflated is None:
            self.inflated = np.zeros((0, 2), np.int64)

    def trail_until(self, step: int) -> np.ndarray:
        """The continuous path from the start to state ``step``."""
        return self.trail[: int(self.trail_end[min(step, self.steps)]) + 1]

    def trail_step(self, step: int) -> np.ndarray:
        """The stretch of the continuous path that reaching state ``step`` adds: from the point
        where state ``step - 1`` was reached to the one where ``step`` is, both included (state
        0: the start alone). The stretches of states 0..s, each after the first without its
        first point, make :meth:`trail_until` (s)."""
        step = min(step, self.steps)
        first = int(self.trail_end[step - 1]) if step > 0 else 0
        return self.trail[first: int(self.trail_end[step]) + 1]

    @property
    def states(self) -> int:
        return len(self.positions)

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    def own_rays(self) -> RaySet:
        """The rays of the backend the episode ran on."""
        return self.physics if self.backend == "physics" and self.physics is not None else self.grid

    def position_at(self, step: int, frac: float) -> np.ndarray:
        """Agent centre a fraction ``frac`` in [0, 1] of the way through move ``step``."""
        if frac <= 0.0 or step >= self.steps:
            return self.positions[min(step, self.steps)]
        sel = self.sub_step == step
        pts = np.vstack([self.positions[step][None], self.sub_positions[sel]])
        ts = np.concatenate([[self.times[step]], self.sub_times[sel]])
        t = self.times[step] + frac * (ts[-1] - self.times[step]) if len(ts) > 1 else ts[0]
        if len(ts) < 2 or ts[-1] <= ts[0]:
            k = frac * (len(pts) - 1)
            i = min(int(k), len(pts) - 2) if len(pts) > 1 else 0
            return pts[i] + (pts[min(i + 1, len(pts) - 1)] - pts[i]) * (k - i)
        return np.array([np.interp(t, ts, pts[:, 0]), np.interp(t, ts, pts[:, 1])])

    def move_text(self, s: int) -> str:
        """'NE (optimal: NE, E)' for state s < T; '' at the final state."""
        ep = self.episode
        if s >= self.steps:
            return ""
        a = ep.actions[s]
        opt = [NAMES[i] for i in range(8) if ep.optimal[s] >> i & 1]
        return f"{NAMES[a]} (optimal: {', '.join(opt) if opt else '-'})"


def _grid_motion(ep, positions, radius):
    """Nominal times and glide positions for a grid episode."""
    T = len(ep.actions)
    times = np.zeros(T + 1)
    subs, sub_t, sub_k = [], [], []
    frac = (np.arange(GRID_SUBSTEPS) + 1) / GRID_SUBSTEPS
    for t in range(T):
        a = ep.actions[t]
        p0, p1 = positions[t], positions[t + 1]
        if ep.statuses[t] == "arrived":
            dur = STEP_LENGTH[a] / GRID_SPEED
            pts = p0 + (p1 - p0) * frac[:, None]
        else:  # a bump: toward the contact (half a move away) until the sphere touches, and back
            d = DIRS[a]
            reach = max(0.5 * math.hypot(*d) - radius, 0.05)
            dur = 2 * reach / GRID_SPEED
            out = np.minimum(frac * 2, 2 - frac * 2)
            pts = p0 + (d / math.hypot(*d))[None, :] * (reach * out)[:, None]
        times[t + 1] = times[t] + dur
        subs.append(pts)
        sub_t.append(times[t] + dur * frac)
        sub_k.append(np.full(len(pts), t))
    return times, subs, sub_t, sub_k


def _physics_motion(ep, positions):
    """Times of the physics sub-steps: a step's trajectory holds its K + 1 sub-step centres,
    the first at the step's start, evenly spaced over its sim_time."""
    T = len(ep.actions)
    times = np.zeros(T + 1)
    subs, sub_t, sub_k = [], [], []
    for t in range(T):
        dur = float(ep.sim_time[t]) if t < len(ep.sim_time) else 0.0
        times[t + 1] = times[t] + dur
        traj = np.asarray(ep.trajectory[t], dtype=np.float64).reshape(-1, 2) if t < len(ep.trajectory) else np.zeros((0, 2))
        k = len(traj) - 1
        if k >= 1:
            inner = traj[1:]
            ts = times[t] + dur * np.arange(1, k + 1) / k
            if ep.statuses[t] != "arrived":
                # the agent touched (or ran out of time) and was put back: end on its cell centre
                inner = np.vstack([inner, positions[t + 1][None]])
                ts = np.append(ts, times[t + 1])
            subs.append(inner)
            sub_t.append(ts)
            sub_k.append(np.full(len(inner), t))
    return times, subs, sub_t, sub_k


def _trail(ep, positions, backend: str, subs, sub_k) -> tuple[np.ndarray, np.ndarray]:
    """(trail, trail_end) of an episode: physics from its outcomes' trajectories, the grid from
    its glide."""
    pts, ends = [positions[:1]], [0]
    for t in range(len(positions) - 1):
        if backend == "physics":
            traj = np.asarray(ep.trajectory[t], dtype=np.float64).reshape(-1, 2) if t < len(ep.trajectory) else None
            move = traj[1:] if traj is not None and len(traj) > 1 else positions[t + 1][None]
        else:
            move = np.concatenate([s for s, k in zip(subs, sub_k) if len(k) and k[0] == t] or [positions[t + 1][None]])
        pts.append(move)
        ends.append(ends[-1] + len(move))
    return np.concatenate(pts), np.asarray(ends, dtype=np.int64)


def _contacts(ep, times) -> tuple[np.ndarray, ...]:
    """(points, impulses, times, steps) of the contacts an episode's outcomes reported; a
    contact's world-clock time is placed within its step on the episode's clock."""
    pts, imp, ts, ks = [], [], [], []
    for t, cs in enumerate(getattr(ep, "contacts", []) or []):
        for c in cs:
            pts.append(tuple(c.point))
            imp.append(float(c.impulse))
            ts.append(float(np.clip(c.time, times[t], times[min(t + 1, len(times) - 1)])))
            ks.append(t)
    return (np.asarray(pts, dtype=np.float64).reshape(-1, 2), np.asarray(imp, dtype=np.float64),
            np.asarray(ts, dtype=np.float64), np.asarray(ks, dtype=np.int64))


def build_track(episode, backend: str = "grid", expert_rule: str = "free", physics_config=None,
                with_physics: bool = True, disagree_tol: float = DISAGREE_TOL) -> Track:
    """Everything a recording or a video of ``episode`` needs.

    ``backend`` names where the episode ran; ``expert_rule`` the diagonal rule of the expert's
    path; ``with_physics`` also casts the physics rays (both backends then have both ray sets).
    """
    from gridnav.expert import astar

    world = episode.world
    positions = np.asarray(episode.positions, dtype=np.float64).reshape(-1, 2)
    cells = np.asarray(episode.cells, dtype=np.int64).reshape(-1, 2)
    radius = agent_radius(physics_config)
    if backend == "physics":
        times, subs, sub_t, sub_k = _physics_motion(episode, positions)
    else:
        times, subs, sub_t, sub_k = _grid_motion(episode, positions, radius)
    grid = grid_rays(world.occupancy, cells)
    seen = episode.sensors if backend == "physics" else None
    phys = physics_rays(world, positions, physics_config, seen) if with_physics else None
    if phys is not None:
        disagree = np.abs(grid.readings - phys.readings) > disagree_tol
    else:
        disagree = np.zeros_like(grid.readings, dtype=bool)
    obstacles, is_wall = blocked_cells(raw_obstacles(world))  # the grid rays read world.occupancy
    path = np.asarray(astar(world.occupancy, world.start, world.goal, expert_rule), dtype=np.int64).reshape(-1, 2)
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    trail, trail_end = _trail(episode, positions, backend, subs, sub_k)
    c_pts, c_imp, c_t, c_k = _contacts(episode, times)
    return Track(episode, backend, radius, positions, cells, times,
                 cat(subs, (0, 2)), cat(sub_t, (0,)), cat(sub_k, (0,)).astype(np.int64),
                 grid, phys, disagree, path, obstacles, is_wall, trail, trail_end, c_pts, c_imp, c_t, c_k,
                 inflated_cells(world))


def build_tracks(episodes, config=None, with_physics: bool = True, disagree_tol: float = DISAGREE_TOL) -> list[Track]:
    """:func:`build_track` for episodes run under ``config`` (a gridnav.evaluate.EvalConfig;
    None: its defaults), which names the backend, the expert's rule and the backend's options."""
    if config is None:
        from gridnav.evaluate import EvalConfig

        config = EvalConfig()
    return [build_track(e, config.backend, config.expert_rule, config.options, with_physics, disagree_tol)
            for e in episodes]
