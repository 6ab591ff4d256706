"""gridnav.backend: GridBackend (legal moves arrive, illegal ones collide and leave the agent in
place) and the registry of backends by name (physics registers itself on import)."""

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import gridnav.backend as backend_mod
from gridnav import ConfigError, GridWorld, WorldConfig, astar, generate_world, grid_sensors
from gridnav.backend import Backend, GridBackend, Outcome, backend_names, make_backend, register_backend
from gridnav.directions import from_delta
from gridnav_reference import MOVES, move_legal

# S (1, 1) has blocked cells north (1, 2) and east (2, 1); G sits in the SE corner.
MAP = """
....
.#..
.S#.
...G
"""

N, NE, E, SE, S, SW, W, NW = range(8)


@pytest.fixture
def world():
    return GridWorld.from_ascii(MAP)


def test_is_a_backend(world):
    b = GridBackend(world)
    assert isinstance(b, Backend)
    assert b.cell == (1, 1) and b.position == (1.5, 1.5)


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
@pytest.mark.parametrize("action, hit", [(N, (1, 2)), (E, (2, 1))])
def test_move_into_blocked_cell_collides(world, rule, action, hit):
    b = GridBackend(world, rule)
    o = b.step(action)
    assert isinstance(o, Outcome)
    assert o.status == "collision" and o.cell == (1, 1) and o.hit == hit
    dx, dy = MOVES[action]
    assert o.contact == (1.5 + 0.5 * dx, 1.5 + 0.5 * dy)
    assert b.cell == (1, 1) and b.position == (1.5, 1.5)


@pytest.mark.parametrize("action, target, hit", [
    (NE, (2, 2), (2, 1)),  # squeezes between (2, 1) and (1, 2)
    (SE, (2, 0), (2, 1)),  # cuts the corner of (2, 1)
    (NW, (0, 2), (1, 2)),  # cuts the corner of (1, 2)
])
def test_corner_cut_collides_only_under_no_corner_cut(world, action, target, hit):
    b = GridBackend(world, "no-corner-cut")
    o = b.step(action)
    assert o.status == "collision" and o.cell == (1, 1) and b.cell == (1, 1)
    assert o.hit == hit
    f = GridBackend(world, "free")
    o = f.step(action)
    assert o.status == "arrived" and o.cell == target and f.cell == target
    assert f.position == (target[0] + 0.5, target[1] + 0.5)
    assert o.hit is None and o.contact is None


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_legal_moves_arrive(world, rule):
    for action, target in [(S, (1, 0)), (SW, (0, 0)), (W, (0, 1))]:
        b = GridBackend(world, rule)
        o = b.step(action)
        assert o.status == "arrived" and o.cell == target and b.cell == target


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
@pytest.mark.parametrize("cell, actions", [
    ((0, 0), [SE, S, SW, W, NW]),
    ((3, 0), [NE, E, SE, S, SW]),
    ((0, 3), [N, NE, SW, W, NW]),
    ((3, 3), [N, NE, E, SE, NW]),
])
def test_moves_off_the_grid_collide_with_the_boundary(world, rule, cell, actions):
    b = GridBackend(world, rule)
    for a in actions:
        b.reset(cell)
        o = b.step(a)
        assert o.status == "collision" and o.hit == "boundary" and o.cell == cell and b.cell == cell


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_random_moves_match_the_rule(rule):
    rng = np.random.default_rng(12)
    for _ in range(40):
        w = generate_world(WorldConfig(size=10, obstacle_prob=0.3, min_start_goal_distance=3.0),
                           np.random.default_rng(int(rng.integers(2**31))))
        b = GridBackend(w, rule)
        free = np.argwhere(~w.occupancy)
        for _ in range(50):
            y, x = free[rng.integers(len(free))]
            cell = (int(x), int(y))
            a = int(rng.integers(8))
            b.reset(cell)
            o = b.step(a)
            if move_legal(w.occupancy, cell[0], cell[1], a, rule):
                assert o.status == "arrived" and o.cell == (cell[0] + MOVES[a][0], cell[1] + MOVES[a][1])
            else:
                assert o.status == "collision" and o.cell == cell
            assert b.cell == o.cell


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_following_the_astar_path_arrives_at_the_goal(rule):
    config = WorldConfig(obstacle_prob=0.25, wall_count=2, diagonal=rule)
    for seed in range(200):
        w = generate_world(config, np.random.default_rng(seed))
        path = astar(w.occupancy, w.start, w.goal, rule)
        b = GridBackend(w, rule)
        b.reset()
        assert b.cell == w.start
        for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
            o = b.step(from_delta(x1 - x0, y1 - y0))
            assert o.status == "arrived" and o.cell == (x1, y1)
        assert b.cell == w.goal


def test_free_path_in_a_no_corner_cut_backend_collides_exactly_at_corner_cuts():
    collided = 0
    for seed in range(200):
        w = generate_world(WorldConfig(obstacle_prob=0.3), np.random.default_rng(seed))
        path = astar(w.occupancy, w.start, w.goal, "free")
        b = GridBackend(w, "no-corner-cut")
        for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
            a = from_delta(x1 - x0, y1 - y0)
            b.reset((x0, y0))
            o = b.step(a)
            if move_legal(w.occupancy, x0, y0, a, "no-corner-cut"):
                assert o.status == "arrived"
            else:
                assert o.status == "collision" and o.cell == (x0, y0)
                collided += 1
    assert collided > 0


def test_read_sensors(world):
    b = GridBackend(world)
    got = b.read_sensors()
    assert got.dtype == np.float64
    assert got.tolist() == grid_sensors(world.occupancy, np.array([[1, 1]])).astype(float).tolist()
    assert got.tolist() == [[0.0, 2.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]]  # NE ray passes the squeeze
    pts = b.read_sensors([(3.5, 0.5), (0.2, 3.9)])  # world coordinates -> their cells
    assert pts.tolist() == grid_sensors(world.occupancy, np.array([[3, 0], [0, 3]])).astype(float).tolist()


def test_reset_and_step_validation(world):
    b = GridBackend(world)
    for bad in [(1, 2), (4, 0), (-1, 0), (0, 4)]:
        with pytest.raises(ConfigError) as info:
            b.reset(bad)
        assert info.value.field == "cell"
    assert b.cell == (1, 1)
    for bad in [-1, 8]:
        with pytest.raises(ConfigError) as info:
            b.step(bad)
        assert info.value.field == "action"
    b.reset((3, 3))
    assert b.cell == (3, 3)
    b.reset()
    assert b.cell == world.start
    with pytest.raises(ConfigError) as info:
        GridBackend(world, "sideways")
    assert info.value.field == "diagonal"


# ----------------------------------------------------------------------------- registry

@pytest.fixture
def registry(monkeypatch):
    """A copy of the registry for one test, so a probe backend does not outlive it."""
    monkeypatch.setattr(backend_mod, "_SPECS", dict(backend_mod._SPECS))


def test_a_registered_factory_is_called_with_world_config_seed_and_index(world, registry):
    from gridnav.evaluate import EvalConfig

    calls = []

    def probe(w, config, seed, index):
        calls.append((w, config, seed, index))
        return GridBackend(w, "no-corner-cut")

    register_backend("probe", probe)
    assert backend_names()[0] == "grid" and backend_names()[-1] == "probe"
    config = EvalConfig()
    b = make_backend("probe", world, config, 7, 3)
    assert calls == [(world, config, 7, 3)]
    assert isinstance(b, GridBackend) and b.diagonal == "no-corner-cut"


def test_grid_is_built_in_and_follows_the_config_rule(world):
    from gridnav.evaluate import EvalConfig
    from gridnav.evaluate import make_backend as eval_make_backend

    b = make_backend("grid", world, EvalConfig(diagonal="no-corner-cut"), 0, 0)
    assert type(b) is GridBackend and b.diagonal == "no-corner-cut"
    assert b.step(NE).status == "collision"  # (1, 1) -> (2, 2) cuts the corner of (1, 2) and (2, 1)
    assert type(eval_make_backend(world, EvalConfig(), 0, 0)) is GridBackend


def test_unknown_backend_names_the_registered_ones(world, registry):
    from gridnav.evaluate import EvalConfig

    register_backend("probe", lambda w, c, s, i: GridBackend(w))
    with pytest.raises(ConfigError) as info:
        make_backend("gazebo", world, EvalConfig(), 0, 0)
    assert info.value.field == "backend" and info.value.value == "gazebo"
    assert "grid" in str(info.value) and "probe" in str(info.value) and "registers its own" in str(info.value)
    with pytest.raises(ConfigError, match="gazebo"):
        EvalConfig(backend="gazebo")


def test_any_registered_backend_is_an_eval_config_backend_and_the_expert_succeeds_on_it(registry):
    """A backend registered by a test, with its own expert rule and options type: EvalConfig
    takes it by name, hands it its options, and the expert reaches every goal through it."""
    from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes

    @dataclass(frozen=True)
    class ProbeOptions:
        rule: str = "no-corner-cut"

    built = []

    def probe(w, config, seed, index):
        built.append((config.options, index))
        return GridBackend(w, config.options.rule, config.rays)

    register_backend("probe", probe, diagonal="no-corner-cut", options=ProbeOptions)
    config = EvalConfig(backend="probe", options=ProbeOptions())
    assert config.expert_rule == "no-corner-cut" and EvalConfig(backend="probe").expert_rule == "no-corner-cut"
    assert EvalConfig(backend="grid", diagonal="no-corner-cut").expert_rule == "no-corner-cut"
    assert EvalConfig(backend="grid").expert_rule == "free"
    worlds = eval_worlds(WorldConfig(wall_count=3, diagonal="no-corner-cut"), 20, seed=4)
    episodes = run_episodes(ExpertPolicy(), worlds, config)
    assert [e.outcome for e in episodes] == ["success"] * 20
    assert built == [(ProbeOptions(), i) for i in range(20)]
    with pytest.raises(ConfigError, match="ProbeOptions"):
        EvalConfig(backend="probe", options="fast")
    with pytest.raises(ConfigError, match="options"):
        EvalConfig(backend="grid", options=ProbeOptions())  # grid takes none


@pytest.mark.parametrize("name, factory", [("", lambda *a: None), (3, lambda *a: None), ("x", "not callable")])
def test_register_backend_validation(name, factory, registry):
    with pytest.raises(ConfigError):
        register_backend(name, factory)
    assert backend_names() == backend_mod.backend_names() and "x" not in backend_names()


def test_physics_is_registered_by_importing_physics():
    """In a fresh interpreter: the core alone knows only "grid", and asking for physics says how
    to get it; after ``import physics`` the same config builds a PhysicsWorld whose expert
    uses no-corner-cut (the physics spec's rule)."""
    code = """
import sys
import gridnav, gridnav.evaluate as ev
from gridnav.backend import backend_names
from gridnav.errors import ConfigError
assert "physics" not in sys.modules, "the core imported physics"
assert backend_names() == ("grid",), backend_names()
world = gridnav.GridWorld.from_ascii("S..\\n...\\n..G\\n")
try:
    ev.EvalConfig(backend="physics")
except ConfigError as exc:
    assert "registers its own when imported" in str(exc), exc
else:
    raise AssertionError("an unregistered backend was accepted")
import physics
assert backend_names() == ("grid", "physics"), backend_names()
config = ev.EvalConfig(backend="physics")
assert config.expert_rule == "no-corner-cut"
assert type(ev.make_backend(world, config, 0, 0)) is physics.PhysicsWorld
print("ok")
"""
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=root)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_physics_noise_comes_from_its_own_seed_and_index_stream():
    import physics
    from gridnav.evaluate import EvalConfig, eval_rng

    world = GridWorld.from_ascii(MAP)
    noisy = EvalConfig(backend="physics", options=physics.PhysicsConfig(sensor_noise_std=0.2))
    draws = {}
    for seed, index in [(0, 0), (0, 1), (5, 0)]:
        b = make_backend("physics", world, noisy, seed, index)
        assert isinstance(b, physics.PhysicsWorld)
        draws[seed, index] = b.rng.random(4)
        assert np.array_equal(draws[seed, index], physics.noise_streams(seed, index)[0].random(4))
        assert not np.array_equal(draws[seed, index], eval_rng(seed, index).random(4))  # not the world's stream
    assert len({tuple(v) for v in draws.values()}) == 3


def test_episode_noise_follows_the_evaluation_seed_and_nothing_else_does():
    import physics
    from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes

    worlds = eval_worlds(WorldConfig(diagonal="no-corner-cut"), 3, seed=2)
    sensors = lambda eps: [np.array(e.sensors) for e in eps]  # noqa: E731
    clean = EvalConfig(backend="physics")
    a, b = (sensors(run_episodes(ExpertPolicy(), worlds, clean, seed=s)) for s in (0, 9))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))  # no noise: the seed changes nothing
    noisy = EvalConfig(backend="physics", options=physics.PhysicsConfig(sensor_noise_std=0.2))
    a, a2, b = (sensors(run_episodes(ExpertPolicy(), worlds, noisy, seed=s)) for s in (0, 0, 9))
    assert all(np.array_equal(x, y) for x, y in zip(a, a2))
    assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, b))
