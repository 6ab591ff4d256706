"""physics.PhysicsWorld as a dynamic body: the solver moves it, contacts come from pymunk's
callbacks, the discrete moves and the continuous command, no tunnelling, the expert.

Expected positions come from the geometry of hand-built ASCII worlds (a disc of radius r pressed
on a face at x = X has its centre at X - r, up to the collision slop); the no-tunnelling checks
measure the distance from the agent's centre to every blocked cell independently of pymunk.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest

from gridnav import ConfigError, GridWorld, WorldConfig, generate_world
from gridnav.backend import Outcome
from gridnav.directions import DX, DY, NAMES
from physics import PhysicsConfig, PhysicsOutcome, PhysicsWorld, expert_replay, make_backend, noise_streams, replay_path
from test_physics import SQUEEZE, free_cells, random_world

# A corridor: a wall along the north (y = 2..3), the world's edge east at x = 8.
CORRIDOR = """
########
........
S......G
"""


def _nc_legal(occ, x, y, a) -> bool:
    h, w = occ.shape
    dx, dy = int(DX[a]), int(DY[a])
    nx, ny = x + dx, y + dy
    if not (0 <= nx < w and 0 <= ny < h) or occ[ny, nx]:
        return False
    return not (dx and dy and (occ[y, nx] or occ[ny, x]))


def clearance(points, occ) -> np.ndarray:
    """Distance from each (x, y) point to the nearest blocked cell (inf when none), and to the
    world's edges: (N,) world units; negative inside."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    h, w = occ.shape
    edge = np.minimum.reduce([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]])
    ys, xs = np.nonzero(occ)
    if len(xs) == 0:
        return edge
    lo = np.stack([xs, ys], 1)[None].astype(float)
    d = np.maximum(np.maximum(lo - p[:, None, :], p[:, None, :] - (lo + 1.0)), 0.0)
    return np.minimum(edge, np.hypot(d[..., 0], d[..., 1]).min(axis=1))


# ----------------------------------------------------------------------------- the body

def test_agent_is_a_dynamic_body_moved_by_the_solver():
    pw = PhysicsWorld(GridWorld.from_ascii(SQUEEZE))
    cfg = pw.config
    body = pw.agent_body
    assert body.body_type == pymunk.Body.DYNAMIC and body.mass == cfg.mass > 0
    assert body.moment == pytest.approx(pymunk.moment_for_circle(cfg.mass, 0, cfg.agent_radius))
    pivot, gear = pw.joints
    assert isinstance(pivot, pymunk.PivotJoint) and isinstance(gear, pymunk.GearJoint)
    assert pivot.a is pw.control_body and pivot.b is body and pivot.max_force == cfg.max_force
    assert pw.space.collision_slop == cfg.slop

    # without the solver step nothing moves: the move times out where it started
    real_step = pw.space.step
    pw.space.step = lambda dt: None
    out = pw.step(2)
    assert out.status == "timeout" and pw.position == (0.5, 0.5) and out.sim_time == pytest.approx(cfg.step_timeout)
    assert np.all(out.trajectory == (0.5, 0.5))
    assert pw.drive((3.0, 0.0), 1.0).position == (0.5, 0.5)
    pw.space.step = real_step
    pw.reset()
    out = pw.step(2)
    assert out.status == "arrived" and pw.position[0] > 1.4
    # the joints bound the acceleration: after one control period from rest the speed is at most
    # max_accel * dt (and the control body's velocity is only a command)
    pw.reset()
    r = pw.drive((3.0, 0.0), cfg.dt)
    assert r.command == (3.0, 0.0)
    assert 0 < r.velocity[0] <= cfg.max_accel * cfg.dt * (1 + 1e-9)


def test_contacts_come_from_the_collision_callbacks():
    w = GridWorld.from_ascii(CORRIDOR)
    pw = PhysicsWorld(w)
    r0 = pw.config.agent_radius
    pw.reset((3, 1))
    res = pw.drive((0.0, 3.0), 2.0)  # north into the wall's face y = 2
    assert len(res.contacts) == 1 and len(res.touching) == 1
    c = res.contacts[0]
    assert c.shape in pw.obstacles and pw.shape_box(c.shape) == (0.0, 2.0, 8.0, 3.0)
    assert c.point == pytest.approx((3.5, 2.0), abs=1e-6) and c.normal == pytest.approx((0.0, 1.0))
    assert c.impulse > 0 and 0 < c.depth <= pw.config.slop and c.steps > 0 and c.open
    assert res.position == pytest.approx((3.5, 2.0 - r0), abs=pw.config.slop)
    # driving away separates it (the separate callback closes the contact)
    res = pw.drive((0.0, -3.0), 0.5)
    assert res.contacts == () and res.touching == () and not c.open
    # a disabled handler would see nothing: pymunk's callbacks are the only source
    assert pw.contact_log.begins == 1


# ----------------------------------------------------------------------------- the discrete moves

def test_step_outcomes_on_a_hand_built_world():
    w = GridWorld.from_ascii(SQUEEZE)
    pw = PhysicsWorld(w)
    cfg = pw.config
    tol, r0, slop = cfg.settle_tolerance, cfg.agent_radius, cfg.slop
    assert pw.cell == (0, 0) and pw.position == (0.5, 0.5)

    out = pw.step(2)  # E: arrives on (1, 0)
    assert isinstance(out, Outcome) and isinstance(out, PhysicsOutcome)
    assert out.status == "arrived" and out.cell == (1, 0) == pw.cell
    assert math.dist(pw.position, (1.5, 0.5)) <= tol and out.settle_error <= tol
    assert out.trajectory[0].tolist() == [0.5, 0.5] and out.trajectory[-1].tolist() == list(pw.position)
    assert out.sim_time == pytest.approx((len(out.trajectory) - 1) * cfg.dt)
    assert np.abs(out.trajectory[:, 1] - 0.5).max() < 1e-9  # a straight move on a straight line
    assert 0 <= out.overshoot < 0.05 and out.contact is None and out.hit is None and out.contacts == ()
    # it accelerates, cruises under max_speed and brakes: at least 1 / max_speed seconds
    speeds = np.hypot(*np.diff(out.trajectory, axis=0).T) / cfg.dt
    assert speeds.max() <= cfg.max_speed * (1 + 1e-9) and out.sim_time >= 1.0 / cfg.max_speed

    out = pw.step(1)  # NE from (1, 0): the free-only squeeze past blocked (1, 1) collides
    assert out.status == "collision" and out.cell == (1, 0) == pw.cell
    assert math.dist(pw.position, (1.5, 0.5)) <= tol  # driven back to the cell it left
    # the disc meets the south face y = 1 of the merged box (0, 1)-(2, 2) near centre (1.7, 0.7)
    assert out.contact == pytest.approx((1.5 + 0.5 - r0, 1.0), abs=2 * slop)
    assert out.hit in pw.obstacles and pw.shape_box(out.hit) == (0.0, 1.0, 2.0, 2.0)
    assert all(c.depth <= slop for c in out.contacts) and out.contacts[0].impulse > 0

    out = pw.step(0)  # N into blocked (1, 1): contact on its south face
    assert out.status == "collision" and pw.cell == (1, 0)
    assert out.contact == pytest.approx((1.5, 1.0), abs=2 * slop)
    assert out.trajectory[:, 1].max() <= 1.0 - r0 + slop

    out = pw.step(4)  # S out of the world: the boundary segment
    assert out.status == "collision" and out.hit is pw.boundary[0] and pw.cell == (1, 0)
    assert out.contact == pytest.approx((1.5, 0.0), abs=2 * slop)

    pw.reset((2, 0))
    assert [pw.step(a).status for a in (0, 0)] == ["arrived", "arrived"] and pw.cell == (2, 2) == w.goal
    for bad in (8, -1, 1.0, True, "N"):
        with pytest.raises(ConfigError, match="^action: "):
            pw.step(bad)
    for bad in ((0, 1), (3, 0), (0.5, 0), (0,)):
        with pytest.raises(ConfigError, match="^cell: "):
            pw.reset(bad)


def test_timeout_returns_the_agent():
    pw = PhysicsWorld(GridWorld.from_ascii(SQUEEZE), PhysicsConfig(step_timeout=0.2))
    out = pw.step(2)  # an axis move needs more than 1 / max_speed = 0.33 s
    assert out.status == "timeout" and pw.cell == (0, 0) and out.contacts == ()
    assert math.dist(pw.position, (0.5, 0.5)) <= pw.config.settle_tolerance
    assert out.trajectory[:, 0].max() > 0.6  # it did set off
    assert math.isnan(out.settle_error)


def test_squeeze_replays():
    pw = PhysicsWorld(GridWorld.from_ascii(SQUEEZE))
    free = expert_replay(pw, "free")
    assert free.path == ((0, 0), (1, 0), (2, 1), (2, 2))
    assert [o.status for o in free.outcomes] == ["arrived", "collision"]
    assert not free.completed and free.failed_move == 1 and pw.cell == (1, 0)
    nc = expert_replay(pw, "no-corner-cut")
    assert nc.path == ((0, 0), (1, 0), (2, 0), (2, 1), (2, 2))
    assert nc.completed and pw.cell == (2, 2)
    assert nc.sim_time == pytest.approx(sum(o.sim_time for o in nc.outcomes))
    with pytest.raises(ConfigError, match="^path: "):
        replay_path(pw, [(0, 0), (2, 0)])


@pytest.mark.parametrize("n_worlds, seed", [pytest.param(12, 21, id="12-worlds"),
                                            pytest.param(120, 22, id="120-worlds", marks=pytest.mark.slow)])
def test_every_move_collides_exactly_when_no_corner_cut_forbids_it(n_worlds, seed):
    """From every free cell, every one of the 8 moves: a move into a blocked cell, out of the
    world or a free-only diagonal squeeze reports a collision and returns the agent to its
    cell; every other move arrives."""
    rng = np.random.default_rng(seed)
    squeezes = blocked = 0
    for _ in range(n_worlds):
        w = random_world(rng)
        pw = PhysicsWorld(w)
        occ = w.occupancy
        tol = pw.config.settle_tolerance
        for x, y in free_cells(w).tolist():
            for a in range(8):
                pw.reset((x, y))
                out = pw.step(a)
                legal = _nc_legal(occ, x, y, a)
                assert out.status == ("arrived" if legal else "collision"), (w.render(), (x, y), NAMES[a])
                cx, cy = pw.cell
                assert math.dist(pw.position, (cx + 0.5, cy + 0.5)) <= tol and not out.placed
                if legal:
                    assert pw.cell == (x + DX[a], y + DY[a]) and out.contact is None
                else:
                    assert pw.cell == (x, y)
                    assert out.contact is not None and out.hit in pw.obstacles + pw.boundary
                    nx, ny = x + DX[a], y + DY[a]
                    free_target = 0 <= nx < occ.shape[1] and 0 <= ny < occ.shape[0] and not occ[ny, nx]
                    squeezes += free_target
                    blocked += not free_target
                assert clearance(out.trajectory, occ).min() >= pw.config.agent_radius - pw.config.slop
    assert squeezes > 0 and blocked > 0


def test_no_corner_cut_expert_always_arrives_on_1000_worlds():
    rng = np.random.default_rng(31)
    moves = 0
    for _ in range(1000):
        size = int(rng.integers(6, 17))
        cfg = WorldConfig(size=size, obstacle_prob=float(rng.uniform(0.0, 0.35)), wall_count=int(rng.integers(0, 3)),
                          wall_min_len=2, wall_max_len=min(size, 6), min_start_goal_distance=size / 2,
                          diagonal="no-corner-cut")
        w = generate_world(cfg, rng)  # start and goal connected under no-corner-cut
        pw = PhysicsWorld(w)
        rep = expert_replay(pw, "no-corner-cut")
        assert rep.completed, w.render(list(rep.path))
        assert len(rep.outcomes) == len(rep.path) - 1 and all(o.contacts == () for o in rep.outcomes)
        assert pw.cell == w.goal and math.dist(pw.position, (w.goal[0] + 0.5, w.goal[1] + 0.5)) <= 0.02
        moves += len(rep.outcomes)
    assert moves > 1000 * 3


# ----------------------------------------------------------------------------- the continuous command

def test_drive_clips_to_max_speed_and_updates_the_cell():
    pw = PhysicsWorld(GridWorld.from_ascii(CORRIDOR))
    vmax = pw.config.max_speed
    pw.reset((0, 1))
    r = pw.drive((10.0, 0.0), 0.5)
    assert r.command == pytest.approx((vmax, 0.0)) and r.velocity[0] == pytest.approx(vmax)
    assert r.sim_time == pytest.approx(0.5) and r.contacts == ()
    # from rest: accelerate at max_accel to vmax (0.2 s, 0.3 cells), then cruise for 0.3 s
    assert r.position[0] == pytest.approx(0.5 + 0.3 + vmax * 0.3, abs=0.02)
    assert pw.cell == (int(r.position[0]), 1)
    assert np.array_equal(pw.read_sensors(), pw.read_sensors([r.position]))  # from the continuous pose
    assert pw.read_sensors()[0, 2] == pytest.approx(8.0 - r.position[0] - 0.5)
    for bad in ((1.0,), (np.nan, 0.0), "ab", None):
        with pytest.raises(ConfigError, match="^velocity: "):
            pw.drive(bad, 1.0)
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ConfigError, match="^seconds: "):
            pw.drive((1.0, 0.0), bad)


def test_pushing_into_a_wall_for_10_seconds_stays_outside():
    pw = PhysicsWorld(GridWorld.from_ascii(CORRIDOR))
    r0, slop, vmax = pw.config.agent_radius, pw.config.slop, pw.config.max_speed
    pw.reset((3, 1))
    res = pw.drive((0.0, vmax), 10.0)  # north, into the wall face y = 2
    assert 2.0 - r0 - 1e-3 <= res.position[1] <= 2.0 - r0 + slop
    assert res.position[0] == pytest.approx(3.5, abs=1e-9) and abs(res.velocity[1]) < 1e-6
    pw.reset((0, 1))
    res = pw.drive((vmax, 0.0), 10.0)  # east, into the world's edge x = 8
    assert 8.0 - r0 - 1e-3 <= res.position[0] <= 8.0 - r0 + slop
    assert res.touching and res.touching[0].shape is pw.boundary[1]


def test_pushing_diagonally_along_a_wall_slides():
    pw = PhysicsWorld(GridWorld.from_ascii(CORRIDOR))
    r0, slop, vmax = pw.config.agent_radius, pw.config.slop, pw.config.max_speed
    pw.reset((0, 1))
    v = vmax / math.sqrt(2)
    res = pw.drive((v, v), 1.0)  # NE: meets the wall, then slides east along it
    assert len(res.contacts) == 1 and res.touching
    assert 2.0 - r0 - 1e-3 <= res.position[1] <= 2.0 - r0 + slop
    assert res.position[0] > 1.8 and res.velocity[0] > 0.5 * v and abs(res.velocity[1]) < 1e-3
    # more friction, less slide; no friction slides at the command's tangential speed
    slow = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), PhysicsConfig(friction=0.6))
    slow.reset((0, 1))
    smooth = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), PhysicsConfig(friction=0.0))
    smooth.reset((0, 1))
    assert slow.drive((v, v), 1.0).position[0] < res.position[0] < smooth.drive((v, v), 1.0).position[0]
    assert smooth.velocity[0] == pytest.approx(v, rel=1e-3)


def test_no_tunnelling_in_1e5_drive_commands_over_300_worlds():
    """10^5 commands at max speed in random directions, 1 to 4 pymunk steps each, in 300 random
    worlds with walls: the centre never comes closer than radius - slop to a blocked cell or an
    edge (so never overlaps by more than the slop and never leaves the grid), and the cell the
    backend reports is the one holding the centre."""
    cfg = PhysicsConfig()
    r0, slop, h = cfg.agent_radius, cfg.slop, cfg.substep_dt
    rng = np.random.default_rng(41)
    commands = contacts = 0
    worst = math.inf
    for _ in range(300):
        w = random_world(rng, 4, 16)
        pw = PhysicsWorld(w, cfg)
        occ = w.occupancy
        ang = rng.uniform(0, 2 * math.pi, 334)
        steps = rng.integers(1, 5, 334)
        ends = []
        for a, k in zip(ang.tolist(), steps.tolist()):
            res = pw.drive((cfg.max_speed * math.cos(a), cfg.max_speed * math.sin(a)), k * h)
            ends.append(res.position)
            contacts += len(res.contacts)
        ends = np.array(ends)
        gap = clearance(ends, occ).min()
        worst = min(worst, gap)
        assert gap >= r0 - slop, w.render()
        assert max(c.depth for c in pw.contact_log.contacts) <= slop if pw.contact_log.contacts else True
        x, y = pw.cell
        assert not occ[y, x] and (x, y) == (int(ends[-1, 0]), int(ends[-1, 1]))
        commands += len(ends)
    assert commands >= 100_000 and contacts > 1_000
    assert worst < r0  # the agent did overlap obstacles (inside the slop): the walls were met


# ----------------------------------------------------------------------------- noise

def test_noise_streams_depend_on_seed_and_index():
    draws = {(s, i): tuple(g.random() for g in noise_streams(s, i)) for s in (0, 1) for i in (0, 1)}
    values = [v for pair in draws.values() for v in pair]
    assert len(set(values)) == len(values)  # 8 different first draws: each stream its own
    assert draws[(0, 1)] == tuple(g.random() for g in noise_streams(0, 1))
    w = GridWorld.from_ascii(CORRIDOR)
    from gridnav.evaluate import EvalConfig

    ev = EvalConfig(backend="physics", options=PhysicsConfig(sensor_noise_std=0.1, heading_noise_std=0.1))
    a, b, c = make_backend(w, ev, 7, 3), make_backend(w, ev, 7, 3), make_backend(w, ev, 8, 3)
    ra, rb, rc = a.read_sensors(), b.read_sensors(), c.read_sensors()
    assert np.array_equal(ra, rb) and not np.array_equal(ra, rc)
    assert a.drive((1.0, 0.0), 0.1).command == b.drive((1.0, 0.0), 0.1).command != c.drive((1.0, 0.0), 0.1).command


def test_actuation_noise_turns_and_scales_commands():
    cfg = PhysicsConfig(speed_noise_std=0.1, heading_noise_std=0.05)
    pw = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), cfg, actuation_rng=np.random.default_rng(2))
    cmds = np.array([pw.drive((1.0, 0.0), 0.01).command for _ in range(2000)])
    speed, heading = np.hypot(*cmds.T), np.arctan2(cmds[:, 1], cmds[:, 0])
    assert speed.std() == pytest.approx(0.1, rel=0.1) and abs(speed.mean() - 1.0) < 0.01
    assert heading.std() == pytest.approx(0.05, rel=0.1) and abs(heading.mean()) < 0.005
    fast = np.array([pw.drive((cfg.max_speed, 0.0), 0.01).command for _ in range(200)])
    assert np.hypot(*fast.T).max() <= cfg.max_speed * (1 + 1e-12)  # clipped after the noise
    # actuation noise does not draw from the sensor stream
    s1, s2 = np.random.default_rng(4), np.random.default_rng(4)
    ncfg = PhysicsConfig(sensor_noise_std=0.1, heading_noise_std=0.1)
    p1 = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), ncfg, rng=s1, actuation_rng=np.random.default_rng(0))
    p2 = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), ncfg, rng=s2, actuation_rng=np.random.default_rng(9))
    for p in (p1, p2):
        p.drive((1.0, 0.0), 0.2)
    assert np.array_equal(p1.read_sensors([(1.5, 1.5)]), p2.read_sensors([(1.5, 1.5)]))


def test_noisy_moves_still_settle():
    cfg = PhysicsConfig(speed_noise_std=0.2, heading_noise_std=0.2)
    pw = PhysicsWorld(GridWorld.from_ascii(CORRIDOR), cfg, actuation_rng=np.random.default_rng(5))
    quiet = PhysicsWorld(GridWorld.from_ascii(CORRIDOR))
    noisy_traj = [pw.step(2) for _ in range(5)]
    quiet_traj = [quiet.step(2) for _ in range(5)]
    assert [o.status for o in noisy_traj] == ["arrived"] * 5 and pw.cell == (5, 0)
    assert any(np.abs(o.trajectory[:, 1] - 0.5).max() > 1e-3 for o in noisy_traj)  # the heading wobbles
    assert all(np.abs(o.trajectory[:, 1] - 0.5).max() < 1e-9 for o in quiet_traj)
