"""Every policy `gridnav evaluate --policy` takes, on rectangular maps taller than wide and wider
than tall (MovingAI .map files written here): the planners, the expert, a random walk, trained
classifiers, the egomap model, a GRU from DAgger, and RL policies of every kind, all trained tiny."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import torch  # noqa: E402

from gridnav.app.args import load_policy  # noqa: E402
from gridnav.app.cli import main  # noqa: E402
from gridnav.evaluate import EvalConfig, run_episodes  # noqa: E402
from gridnav.maps import load_map  # noqa: E402
from gridnav.rl import RLConfig, train  # noqa: E402
from gridnav.world import GridWorld  # noqa: E402
from test_bad_folders import egomap  # noqa: E402,F401  (a DAgger folder of an egomap model)
from test_rl_recurrent import TINY  # noqa: E402

# North at the top, as MovingAI files are written; '@' blocked. 23 wide x 9 tall, and 9 x 23.
WIDE = """
.......................
..........@............
...@@@@...@.....@@@....
..........@............
..........@.......@....
....@.....@.......@....
....@.............@....
....@.....@............
.......................
"""
TALL = """
.........
.........
..@@@@...
.........
......@..
......@..
@@@@@.@..
.........
.........
...@.....
...@.....
...@@@@@@
.........
.........
..@......
..@......
..@...@@.
.........
.....@...
.....@...
.........
.........
.........
"""
PLANNERS = ["expert", "bug2", "mapping"]
"""Policies that reach every goal of these maps."""
LEARNED = ["nb", "mlp", "egomap", "gru", "rl-ppo", "rl-ppo-patch", "rl-ppo-masked", "rl-recurrent-ppo", "rl-dqn"]
POLICIES = PLANNERS + ["random"] + LEARNED


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("maps")
    out = {}
    for name, text in (("wide", WIDE), ("tall", TALL)):
        rows = text.strip().splitlines()
        path = root / f"{name}.map"
        path.write_text(f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n" + "\n".join(rows) + "\n")
        out[name] = path
    assert load_map(out["wide"]).occupancy.shape == (9, 23) and load_map(out["tall"]).occupancy.shape == (23, 9)
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory, egomap) -> dict[str, Path]:  # noqa: F811
    """A trained folder per learned policy, at a tiny budget on square worlds (the classifiers'
    data 10 x 10, the rest 20 x 20)."""
    root = tmp_path_factory.mktemp("policies")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert main(["generate", "--runs", "30", "--size", "10", "--out", str(root / "d.parquet")]) == 0
        for model in ("nb", "mlp"):
            assert main(["train", "--data", str(root / "d.parquet"), "--model", model, "--out", str(root / model)]) == 0
        assert main(["dagger", "--model", "gru", "--runs", "12", "--iterations", "0", "--eval-worlds", "3",
                     "--epochs", "1", "--out", str(root / "gru")]) == 0
        assert main(["rl", "--algo", "dqn", "--steps", "64", "--out", str(root / "rl-dqn")]) == 0
        for name, cfg in {"rl-ppo": RLConfig(algo="ppo", steps=128, **TINY),
                          "rl-ppo-patch": RLConfig(algo="ppo", env={"features": "patch"}, steps=128, **TINY),
                          "rl-ppo-masked": RLConfig(algo="ppo", mask=True, steps=128, **TINY),
                          "rl-recurrent-ppo": RLConfig(algo="recurrent-ppo", steps=128, lstm_hidden=8, **TINY)}.items():
            train(cfg).save(root / name)
    finally:
        torch.set_num_threads(threads)
    return {**{k: root / k for k in LEARNED if k != "egomap"}, "egomap": egomap}


def _spec(name: str, folders) -> str:
    return str(folders[name]) if name in LEARNED else name


@pytest.mark.parametrize("shape", ["tall", "wide"])
@pytest.mark.parametrize("name", POLICIES)
def test_every_policy_drives_on_a_rectangular_map(name, shape, maps, folders, tmp_path, capsys):
    out = tmp_path / "e.json"
    rc = main(["evaluate", "--policy", _spec(name, folders), "--map", str(maps[shape]), "--worlds", "5",
               "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    record = json.loads(out.read_text())
    assert record["episodes"] == 5
    if name in PLANNERS:
        assert record["success_rate"] == 1.0


def _corner_worlds(path) -> list[GridWorld]:
    """Start and goal in opposite corners, both ways round: goal offsets as long as the map."""
    occ = load_map(path).occupancy
    h, w = occ.shape
    pairs = [((0, 0), (w - 1, h - 1)), ((w - 1, h - 1), (0, 0)), ((w - 1, 0), (0, h - 1)), ((0, h - 1), (w - 1, 0))]
    return [GridWorld(occ, s, g) for s, g in pairs]


@pytest.mark.parametrize("name", POLICIES)
def test_every_policy_drives_corner_to_corner(name, maps, folders):
    """Goals 22 cells away along the long side: further than any offset of the 20 x 20 worlds
    the learned policies were trained on."""
    for shape in ("tall", "wide"):
        worlds = _corner_worlds(maps[shape])
        h, w = worlds[0].occupancy.shape
        episodes = run_episodes(load_policy(_spec(name, folders)), worlds, EvalConfig())
        assert len(episodes) == 4
        for e in episodes:
            cells = np.asarray(e.cells).reshape(-1, 2)
            assert len(cells) == e.steps + 1 and np.all((cells >= 0) & (cells < [w, h]))
        if name in PLANNERS:
            assert [e.outcome for e in episodes] == ["success"] * 4, (shape, name)


def test_belief_maps_and_crops_keep_height_and_width_apart():
    """A 7 wide x 3 tall arena, the robot in its north-east corner cell (6, 2): its west and
    south rays run to the edges, its south-west one reads 0 (a blocked neighbour), and the crop
    pads outside the arena (north, east) as blocked."""
    from gridnav.policies import BeliefMaps, egocentric_crops
    from gridnav.policies.beliefs import FREE, UNKNOWN

    maps = BeliefMaps(1, (3, 7))
    assert maps.free.shape == maps.blocked.shape == (1, 3, 7)
    obs = {f"sensor_{i}": np.array([0.0]) for i in range(8)}
    obs.update(sensor_6=np.array([6.0]), sensor_4=np.array([2.0]), cell_x=np.array([6]), cell_y=np.array([2]))
    maps.update(obs, np.array([0]))
    st = maps.state(0)
    assert st.shape == (3, 7)
    assert st[2].tolist() == [FREE] * 7 and st[:, 6].tolist() == [FREE] * 3
    assert st[0, 0] == UNKNOWN  # no ray reached it
    assert list(zip(*np.nonzero(maps.occupancy(0)))) == [(1, 5)]  # the rays' other zeros point outside
    crop = egocentric_crops(maps, [0], [6], [2], 1)[0]  # north up: row 0 is y = 3, outside
    assert crop[1].tolist() == [[1, 1, 1], [0, 0, 1], [1, 0, 1]]  # blocked: outside, and (5, 1)
    assert crop[0].tolist() == [[0, 0, 0], [1, 1, 0], [0, 1, 0]]  # free: west, centre, south
