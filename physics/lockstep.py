"""Compiled per-agent logic of the batched physics worlds (:mod:`physics.batched`): numba ports of
what :class:`physics.PhysicsWorld` and the physics environments compute per agent in Python, each
giving the same floats on one machine (tested against the Python it ports):

- :func:`py_hypot`: CPython's ``math.hypot`` (libm's ``hypot``, numba's, differs from it in the
  last bit for ~0.5% of arguments); :func:`speed` is pymunk's ``Vec2d.length``
  (``sqrt(x**2 + y**2)``, whose ``x**2`` is libm's ``pow``, not ``x * x``);
- :func:`command`: ``PhysicsWorld._command`` (actuation noise, then the speed clipped);
- :func:`move_period`: one control period of ``PhysicsWorld.step``'s controller (``_goto`` toward
  the target cell, the return after a collision or a time-out, the placement after a failed
  return) for every agent at once; :func:`drive_commands`, :func:`drive_cells`: ``drive``'s;
- :func:`cost_to_go` and :func:`drive_outcome`: the continuous environment's cost-to-go,
  success and reward; :func:`move_rewards`: the 8-move reward (:func:`gridnav.envs.reward.reward`);
  :func:`optimal_actions`, :func:`patches`: the info's optimal moves, the patch observation;
- :func:`scatter_bodies`, :func:`gather_bodies`, :func:`live_spaces`: the bookkeeping of the
  batched body reads and writes.

Units as :mod:`physics.world`: world units are cells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gridnav.directions import STEP_LENGTH
from gridnav.envs.grid_vector import patch_window
from gridnav.envs.reward import reward
from gridnav.portable import two_prod
from gridnav.expert import optimal_mask_at

IDLE, FORWARD, RETURN = 0, 1, 2
"""Phase of an agent's move: not moving (frozen until its next move), toward the target cell,
back to the cell it left."""
ARRIVED, COLLISION, TIMEOUT = 0, 1, 2
"""How a move ended (``PhysicsOutcome.status``: arrived, collision, timeout)."""

_DBL_MIN = 2.2250738585072014e-308
_LEN = STEP_LENGTH.copy()


@njit(cache=True)
def py_hypot(x, y):
    """``math.hypot(x, y)`` as CPython 3.11 computes it (``vector_norm`` of two coordinates:
    scaled by a power of two, squares summed with compensation, one differential correction)."""
    x = abs(x)
    y = abs(y)
    m = 0.0
    if x > m:
        m = x
    if y > m:
        m = y
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if m == 0.0:
        return m
    post = 1.0
    _, e = math.frexp(m)
    if e < -1023:  # subnormal: CPython rescales by DBL_MIN first
        x /= _DBL_MIN
        y /= _DBL_MIN
        post = _DBL_MIN
        _, e = math.frexp(m / _DBL_MIN)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        v *= scale
        hi, lo = two_prod(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = two_prod(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return post * (h / scale)


@njit(cache=True, inline="always")
def speed(vx, vy, two):
    """pymunk's ``Vec2d.length``, ``sqrt(x**2 + y**2)``; ``two`` is 2.0 passed at run time, so
    the power is libm's ``pow`` (as CPython's ``**``), not folded into a product."""
    return math.sqrt(math.pow(vx, two) + math.pow(vy, two))


@njit(cache=True, inline="always")
def command(vx, vy, noisy, ds, dh, speed_std, heading_std, vmax):
    """``PhysicsWorld._command``: turn by ``dh * heading_std`` and scale by ``1 + ds * speed_std``
    (with actuation noise; ``ds, dh`` the two standard normals it draws), then clip the speed."""
    if noisy:
        c = math.cos(dh * heading_std)
        s = math.sin(dh * heading_std)
        k = max(0.0, 1.0 + ds * speed_std)
        vx, vy = k * (c * vx - s * vy), k * (s * vx + c * vy)
    sp = py_hypot(vx, vy)
    if sp > vmax:
        vx, vy = vx * vmax / sp, vy * vmax / sp
    return vx, vy


@njit(cache=True)
def move_period(phase, stepping, touched, n_fwd, n_ret, status, placed, pos, vel, target, home,
                params, noise, ptr, cmd, done):
    """One control period of every agent's move. First the end of the last period for the
    agents it stepped (a period counted; a forward move that touched something is a collision
    and turns back), then for each moving agent what ``_goto`` does at the top of its loop: a
    forward move out of periods is a time-out and turns back, a return out of periods is placed
    on its cell, an agent within ``settle_tolerance`` below ``settle_speed`` arrives; any other
    gets its command in ``cmd`` and ``stepping`` (the next ``substeps`` pymunk steps move it).
    ``done[i]``: agent i's move ended now. ``params``: periods, tolerance, settle speed, max
    speed, brake, gain, noisy, speed std, heading std, 2.0. ``noise[i, ptr[i]:]``: agent i's
    standard normals, two per command."""
    periods, tol, vtol, vmax, brake, gain, noisy, sstd, hstd, two = params
    for i in range(phase.shape[0]):
        done[i] = False
        cmd[i, 0] = 0.0
        cmd[i, 1] = 0.0
        if stepping[i]:
            stepping[i] = False
            if phase[i] == FORWARD:
                n_fwd[i] += 1
                if touched[i]:
                    status[i] = COLLISION
                    phase[i] = RETURN
            else:
                n_ret[i] += 1
        if phase[i] == IDLE:
            continue
        if phase[i] == FORWARD and n_fwd[i] >= periods:
            status[i] = TIMEOUT
            phase[i] = RETURN
        if phase[i] == RETURN and n_ret[i] >= periods:
            placed[i] = True
            phase[i] = IDLE
            done[i] = True
            continue
        tx, ty = (target[i, 0], target[i, 1]) if phase[i] == FORWARD else (home[i, 0], home[i, 1])
        ex = tx - pos[i, 0]
        ey = ty - pos[i, 1]
        d = py_hypot(ex, ey)
        if d <= tol and speed(vel[i, 0], vel[i, 1], two) <= vtol:
            if phase[i] == FORWARD:
                status[i] = ARRIVED
            phase[i] = IDLE
            done[i] = True
            continue
        s = min(vmax, math.sqrt(brake * d), gain * d) / d if d > 0.0 else 0.0
        k = ptr[i]
        if noisy:
            ptr[i] = k + 2
        cmd[i, 0], cmd[i, 1] = command(ex * s, ey * s, noisy, noise[i, k], noise[i, k + 1], sstd, hstd, vmax)
        stepping[i] = True


@njit(cache=True)
def drive_commands(moving, vel, params, noise, ptr, cmd):
    """``PhysicsWorld.drive``'s command for every moving agent (0 for the others): ``vel`` the
    asked velocities, ``params`` max speed, noisy, speed std, heading std."""
    vmax, noisy, sstd, hstd = params
    for i in range(moving.shape[0]):
        cmd[i, 0] = 0.0
        cmd[i, 1] = 0.0
        if moving[i]:
            k = ptr[i]
            if noisy:
                ptr[i] = k + 2
            cmd[i, 0], cmd[i, 1] = command(vel[i, 0], vel[i, 1], noisy, noise[i, k], noise[i, k + 1], sstd, hstd, vmax)


@njit(cache=True)
def cost_to_go(dist, occ, px, py):
    """:func:`physics.envs.cost_to_go` of one position (``dist``, ``occ``: one world's [y, x])."""
    h, w = occ.shape
    cx = min(max(int(math.floor(px)), 0), w - 1)
    cy = min(max(int(math.floor(py)), 0), h - 1)
    best = math.inf
    for y in range(max(cy - 1, 0), min(cy + 2, h)):
        for x in range(max(cx - 1, 0), min(cx + 2, w)):
            d = dist[y, x]
            if not occ[y, x] and math.isfinite(d):
                best = min(best, d + py_hypot(px - x - 0.5, py - y - 0.5))
    return best


@njit(cache=True)
def costs_to_go(dist, occ, site, pos, out):
    """:func:`cost_to_go` of agent i at ``pos[i]`` in world ``site[i]`` into ``out[i]``."""
    for i in range(site.shape[0]):
        s = site[i]
        out[i] = cost_to_go(dist[s], occ[s], pos[i, 0], pos[i, 1])


@njit(cache=True)
def drive_cells(occ, site, pos, cell):
    """``PhysicsWorld.drive``'s cell: the one holding the centre (clamped into the grid) when it
    is free, else the last one."""
    for i in range(site.shape[0]):
        o = occ[site[i]]
        h, w = o.shape
        cx = min(max(int(math.floor(pos[i, 0])), 0), w - 1)
        cy = min(max(int(math.floor(pos[i, 1])), 0), h - 1)
        if not o[cy, cx]:
            cell[i, 0] = cx
            cell[i, 1] = cy


@njit(cache=True)
def drive_outcome(moving, touched, d0, d1, pos, goal, site, params, steps, step_limit,
                  rewards, success, terminated, truncated):
    """The continuous env's success (centre within ``goal_radius`` of the goal cell's centre),
    ends and reward (as ``PhysicsNavEnv.step``) for every agent; 0 and False for the agents
    not moving. ``params``: goal radius, step cost, progress scale, collision penalty, arrival
    reward, end on collision, shaping, gamma, scale."""
    radius, step_cost, progress, penalty, arrival, end_on_collision, shaping, gamma, scale = params
    for i in range(moving.shape[0]):
        s = site[i]
        success[i] = py_hypot(pos[i, 0] - goal[s, 0] - 0.5, pos[i, 1] - goal[s, 1] - 0.5) <= radius
        rewards[i] = 0.0
        terminated[i] = False
        truncated[i] = False
        if not moving[i]:
            continue
        term = success[i] or (touched[i] and end_on_collision)
        r = -step_cost + progress * (d0[i] - d1[i])
        if touched[i]:
            r -= penalty
        if success[i]:
            r += arrival
        if shaping:
            r += gamma * (0.0 if term else -scale * d1[i]) + scale * d0[i]
        steps[i] += 1
        rewards[i] = r
        terminated[i] = term
        truncated[i] = (not term) and steps[i] >= step_limit


@njit(cache=True)
def move_rewards(moving, actions, collision, cell0, cell, dist, goal, site, params, steps, step_limit,
                 rewards, success, terminated, truncated):
    """The 8-move env's success (on the goal cell), ends and reward for every agent (as
    ``PhysicsNavEnv.step`` with :func:`gridnav.envs.reward.reward`). ``params``: step cost,
    collision penalty, arrival reward, end on collision, shaping, gamma, scale."""
    step_cost, penalty, arrival, end_on_collision, shaping, gamma, scale = params
    for i in range(moving.shape[0]):
        s = site[i]
        success[i] = cell[i, 0] == goal[s, 0] and cell[i, 1] == goal[s, 1]
        rewards[i] = 0.0
        terminated[i] = False
        truncated[i] = False
        if not moving[i]:
            continue
        term = success[i] or (collision[i] and end_on_collision)
        rewards[i] = reward(step_cost, _LEN[actions[i]], penalty, collision[i], arrival, success[i], shaping,
                            gamma, scale, term, dist[s, cell0[i, 1], cell0[i, 0]], dist[s, cell[i, 1], cell[i, 0]])
        steps[i] += 1
        terminated[i] = term
        truncated[i] = (not term) and steps[i] >= step_limit


@njit(cache=True)
def patches(occ, site, cell, half, out):
    """The ``patch`` observation's occupancy window (``gridnav.envs.grid_env.observe``: 1 =
    blocked or outside, rows south to north) around each agent's cell into ``out[i, :k*k]``."""
    for i in range(site.shape[0]):
        patch_window(occ[site[i]], cell[i, 0], cell[i, 1], half, out[i])


@njit(cache=True)
def optimal_actions(occ, dist, reach, site, cell, rule, out):
    """The optimal-move bitmask at each agent's cell (:func:`gridnav.expert.optimal_mask_at`,
    the rule of the pool's ``moves`` table; ``dist`` flat [site, c], ``reach`` its finite cells)."""
    for i in range(site.shape[0]):
        s = site[i]
        out[i] = optimal_mask_at(occ[s], dist[s], reach[s], cell[i, 0], cell[i, 1], rule)


@njit(cache=True)
def _hypots(dx, dy, out):
    for i in range(dx.shape[0]):
        out[i] = py_hypot(dx[i], dy[i])


def py_hypots(dx, dy):
    """:func:`py_hypot` over two 1-D float64 arrays."""
    dx = np.ascontiguousarray(dx, dtype=np.float64)
    out = np.empty(dx.shape[0])
    _hypots(dx, np.ascontiguousarray(dy, dtype=np.float64), out)
    return out


@njit(cache=True)
def scatter_bodies(ids, f, cols, known, code_of, which, pos, vel, spin, codes):
    """Bodies read in one buffer (``ids``, float records ``f``; ``cols``: where position,
    velocity and angular velocity lie in a record) into ``pos``, ``vel``, ``spin`` of the agents
    ``which``; ``codes[r]``: whose record r is (agent i: i, its control body: N + i, the Space's
    static body: -1; ``known`` the sorted body ids, ``code_of`` their codes)."""
    n = pos.shape[0]
    m = known.shape[0]
    p, v, w = cols[0], cols[1], cols[2]
    for r in range(ids.shape[0]):
        j = np.searchsorted(known, ids[r])
        c = code_of[j] if j < m and known[j] == ids[r] else -1
        codes[r] = c
        if 0 <= c < n and which[c]:
            pos[c, 0] = f[r, p]
            pos[c, 1] = f[r, p + 1]
            vel[c, 0] = f[r, v]
            vel[c, 1] = f[r, v + 1]
            spin[c] = f[r, w]


@njit(cache=True)
def gather_bodies(codes, frozen, vel, spin, cmd, out):
    """Velocity records (vx, vy, w) for the bodies ``codes`` (as :func:`scatter_bodies`): an
    agent's own (zero where ``frozen``), a control body's command, zero for a static body."""
    n = vel.shape[0]
    for r in range(codes.shape[0]):
        c = codes[r]
        out[r, 0] = 0.0
        out[r, 1] = 0.0
        out[r, 2] = 0.0
        if 0 <= c < n:
            if not frozen[c]:
                out[r, 0] = vel[c, 0]
                out[r, 1] = vel[c, 1]
                out[r, 2] = spin[c]
        elif c >= n:
            out[r, 0] = cmd[c - n, 0]
            out[r, 1] = cmd[c - n, 1]


@njit(cache=True)
def live_spaces(home, which, count):
    """The sorted indices of the Spaces (``home[i]``: agent i's, of ``count``) of the agents
    ``which``."""
    seen = np.zeros(count, dtype=np.bool_)
    for i in range(home.shape[0]):
        if which[i]:
            seen[home[i]] = True
    return np.flatnonzero(seen)
