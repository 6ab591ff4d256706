"""Datasets and DAgger on a map (issue 24): ``gridnav generate --map`` and ``gridnav dagger --map``.

Every run of a map dataset is the map with a start and goal drawn by the run's stream
(gridnav.maps.MapSampler); the rows are the same expert's, with the same columns as random
worlds'; the metadata records the map so a dataset is rebuilt only on that map."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from test_cli import _files, run_main
from gridnav.dagger import DaggerConfig, dagger
from gridnav.dataset import (
    DatasetConfig, DatasetMap, dataset_config, expert_path, generate_dataset, load_dataset, rebuild_world,
    rebuild_worlds, with_map, write_dataset,
)
from gridnav.errors import ConfigError, DatasetError, MapError
from gridnav.expert import astar_with_cost, distance_field, optimal_moves
from gridnav.maps import GridMap, MapSampler, draw_world, load_map, occupancy_sha256
from gridnav.policies.imitation import ClassifierLearner
from gridnav.sensors import grid_sensors
from gridnav.world import WorldConfig

ARENA = Path(__file__).parent / "data" / "movingai" / "arena.map"
RECT = """\
...............................
..####.........#.......#####...
.....#.........#...........#...
.....#...###...#...........#...
.........#.....#######.........
.........#.....................
..#####..#..........######.....
.........................#.....
.........................#.....
"""  # 31 wide, 9 high: wider than a random world's 20 cells, and not square




@pytest.fixture
def rect(tmp_path) -> Path:
    p = tmp_path / "maps" / "rect.txt"
    p.parent.mkdir()
    p.write_text(RECT)
    return p


def _config(path, runs=25, expert="bearing", diagonal="free", seed=7, min_distance=None, rays=8):
    gmap = load_map(path)
    return DatasetConfig(runs=runs, world=WorldConfig(diagonal=diagonal), seed=seed, expert=expert, rays=rays,
                         map=DatasetMap.of(gmap, min_distance))


# ----------------------------------------------------------------------------- the drawer

def test_the_sampler_keeps_the_distance_field_rule_of_draw_world():
    """MapSampler (connected components, computed once) draws what the rule "a start whose
    distance field to the goal is finite" draws, draw for draw."""
    maps = [load_map(ARENA)] + [GridMap(np.random.default_rng(s).random((13 + s, 21)) < 0.3 + 0.05 * s, "ascii",
                                        Path(f"r{s}")) for s in range(4)]
    for gmap in maps:
        occ = gmap.occupancy
        ys, xs = np.nonzero(~occ)
        for rule in ("free", "no-corner-cut"):
            sampler = MapSampler(gmap, rule)
            for seed in range(15):
                rng = np.random.default_rng(seed)
                least = min(gmap.width, gmap.height) / 4
                while True:  # the rule, written out on the distance field
                    k = int(rng.integers(len(xs)))
                    goal = (int(xs[k]), int(ys[k]))
                    ok = np.flatnonzero(np.isfinite(distance_field(occ, goal, rule))[ys, xs]
                                        & ((xs - goal[0]) ** 2 + (ys - goal[1]) ** 2 >= least * least))
                    if len(ok):
                        j = ok[int(rng.integers(len(ok)))]
                        want = ((int(xs[j]), int(ys[j])), goal)
                        break
                assert sampler.draw(np.random.default_rng(seed)) == want
                w = draw_world(gmap, np.random.default_rng(seed), rule)
                assert (w.start, w.goal) == want


def test_a_map_without_two_connected_free_cells_is_refused():
    for text in ("###\n#.#\n###", "#.#\n###\n#.#"):
        gmap = GridMap(np.array([[c == "#" for c in row] for row in text.splitlines()]), "ascii", Path("m.txt"))
        with pytest.raises(MapError, match="no two free cells are connected"):
            MapSampler(gmap)
    # diagonal neighbours connect under free, not under no-corner-cut
    gmap = GridMap(np.array([[False, True], [True, False]]), "ascii", Path("d.txt"))
    assert MapSampler(gmap, "free").draw(np.random.default_rng(0), 1.0) in (((0, 0), (1, 1)), ((1, 1), (0, 0)))
    with pytest.raises(MapError, match="no-corner-cut"):
        MapSampler(gmap, "no-corner-cut")


# ----------------------------------------------------------------------------- datasets

@pytest.mark.parametrize("which", ["rect", "arena"])
@pytest.mark.parametrize("expert, diagonal", [("bearing", "free"), ("paper", "no-corner-cut"),
                                              ("astar-goal", "free"), ("bearing", "no-corner-cut")])
def test_rows_are_the_experts_path_and_optimal_moves_on_the_map(rect, which, expert, diagonal):
    path = rect if which == "rect" else ARENA
    config = _config(path, runs=12, expert=expert, diagonal=diagonal)
    df = generate_dataset(config)
    assert list(df["run_id"].unique()) == list(range(12))
    for r, world in enumerate(rebuild_worlds(config, range(12))):
        rows = df[df["run_id"] == r]
        cells = rows[["position_x", "position_y"]].to_numpy()
        want = expert_path(world, expert, diagonal)
        assert [tuple(c) for c in cells] == want[:-1]  # the expert's own path, goal excluded
        masks = optimal_moves(world.occupancy, world.goal, diagonal)
        np.testing.assert_array_equal(rows["optimal_actions"].to_numpy(), masks[cells[:, 1], cells[:, 0]])
        steps = np.diff(np.array(want), axis=0)
        moves = [[(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)].index(tuple(s)) for s in steps]
        np.testing.assert_array_equal(rows["action"].to_numpy(), moves)
        sensors = rows[[f"sensor_{i}" for i in range(8)]].to_numpy()
        np.testing.assert_array_equal(sensors, grid_sensors(world.occupancy, cells))
        d, th = rows["distance_to_goal"].to_numpy(), rows["goal_direction"].to_numpy()
        np.testing.assert_allclose(cells[:, 0] + d * np.sin(th), world.goal[0], atol=1e-9)
        np.testing.assert_allclose(cells[:, 1] + d * np.cos(th), world.goal[1], atol=1e-9)


@pytest.mark.parametrize("which", ["rect", "arena"])
def test_every_start_and_goal_pair_is_valid(rect, which):
    path = rect if which == "rect" else ARENA
    for diagonal in ("free", "no-corner-cut"):
        config = _config(path, runs=60, diagonal=diagonal, seed=3)
        gmap = load_map(path)
        least = min(gmap.width, gmap.height) / 4
        assert config.map.min_distance == least
        df = generate_dataset(config)
        first = df.groupby("run_id").head(1)
        worlds = rebuild_worlds(config, range(60))
        assert len({(w.start, w.goal) for w in worlds}) > 30  # the seed draws many pairs
        for w, (_, row) in zip(worlds, first.iterrows()):
            assert w.occupancy is not None and np.array_equal(w.occupancy, gmap.occupancy)
            assert not gmap.occupancy[w.start[1], w.start[0]] and not gmap.occupancy[w.goal[1], w.goal[0]]
            assert math.dist(w.start, w.goal) >= least and w.start != w.goal
            assert math.isfinite(astar_with_cost(gmap.occupancy, w.start, w.goal, diagonal)[1])
            assert (row["position_x"], row["position_y"]) == w.start  # run r's rows start at its start


def test_rays_and_a_given_min_distance(rect):
    config = _config(rect, runs=10, rays=16, min_distance=12.5)
    df = generate_dataset(config)
    assert [c for c in df.columns if c.startswith("sensor_")] == [f"sensor_{i}" for i in range(16)]
    for r, w in enumerate(rebuild_worlds(config, range(10))):
        assert math.dist(w.start, w.goal) >= 12.5
        rows = df[df["run_id"] == r]
        cells = rows[["position_x", "position_y"]].to_numpy()
        np.testing.assert_array_equal(rows[[f"sensor_{i}" for i in range(16)]].to_numpy(),
                                      grid_sensors(w.occupancy, cells, 16))


def test_the_same_seed_gives_the_same_dataset_for_one_or_two_workers(rect, tmp_path):
    from dataclasses import replace

    for path in (rect, ARENA):
        config = _config(path, runs=30, seed=11)
        one = write_dataset(config, tmp_path / "one.parquet", chunk_runs=7)
        two = write_dataset(replace(config, workers=2), tmp_path / "two.parquet", chunk_runs=7)
        assert one[1] == two[1] > 0
        a, b = pd.read_parquet(one[0]), pd.read_parquet(two[0])
        pd.testing.assert_frame_equal(a, b)
        pd.testing.assert_frame_equal(a, generate_dataset(config).reset_index(drop=True), check_dtype=False)
        other = pd.read_parquet(write_dataset(replace(config, seed=12), tmp_path / "o.parquet")[0])
        assert not (len(other) == len(a) and (other.values == a.values).all())  # the seed matters


def test_cli_workers_one_and_two_write_the_same_rows(rect, tmp_path, capsys):
    for workers in (1, 2):
        rc, out, err = run_main(capsys, "generate", "--map", rect, "--runs", 300, "--seed", 5, "--workers", workers,
                                "--out", tmp_path / f"w{workers}.parquet")
        assert rc == 0 and "300 runs" in out, err
    pd.testing.assert_frame_equal(load_dataset(tmp_path / "w1.parquet"), load_dataset(tmp_path / "w2.parquet"))


def test_the_metadata_records_the_map(rect, tmp_path, capsys):
    out = tmp_path / "d.parquet"
    rc, stdout, err = run_main(capsys, "generate", "--map", rect, "--runs", 8, "--seed", 2, "--diagonal",
                               "no-corner-cut", "--min-distance", 9, "--expert", "paper", "--out", out)
    assert rc == 0, err
    df = load_dataset(out)
    meta = df.attrs["gridnav"]["config"]
    gmap = load_map(rect)
    assert meta["map"] == {"name": "rect.txt", "sha256": occupancy_sha256(gmap.occupancy), "height": 9, "width": 31,
                           "min_distance": 9.0}
    assert meta["world"]["diagonal"] == "no-corner-cut" and meta["expert"] == "paper" and meta["seed"] == 2
    assert df["position_x"].max() > 20  # a 31-wide map's cells pass the file checks
    config = with_map(dataset_config(df), gmap)
    pd.testing.assert_frame_equal(df, generate_dataset(config), check_dtype=False)  # rebuilt exactly from the record
    rc, stdout, _ = run_main(capsys, "info", out)
    assert rc == 0 and f"map rect.txt (31 x 9, sha256 {occupancy_sha256(gmap.occupancy)})" in stdout
    # the digest is of the cells, not of the file
    assert occupancy_sha256(gmap.occupancy) != occupancy_sha256(~gmap.occupancy)
    assert occupancy_sha256(gmap.occupancy) == occupancy_sha256(gmap.occupancy.copy())


def test_a_dataset_of_one_map_is_refused_with_another(rect, tmp_path):
    path, _ = write_dataset(_config(rect, runs=5), tmp_path / "a.parquet")
    config = dataset_config(load_dataset(path))
    with pytest.raises(DatasetError, match="give that map"):
        rebuild_world(config, 0)  # the record alone cannot rebuild a world
    with pytest.raises(DatasetError, match="give that map"):
        with_map(config, None)
    with pytest.raises(DatasetError, match="another map"):
        with_map(config, load_map(ARENA))
    flipped = tmp_path / "flip.txt"  # the same shape, one cell different
    flipped.write_text(RECT.replace("..####", "#.####", 1))
    with pytest.raises(DatasetError, match="another map"):
        with_map(config, load_map(flipped))
    renamed = tmp_path / "renamed.txt"  # the same cells under another name: the same map
    renamed.write_text(RECT)
    assert rebuild_world(with_map(config, load_map(renamed)), 3) == rebuild_world(_config(rect, runs=5), 3)
    random, _ = write_dataset(DatasetConfig(runs=3), tmp_path / "r.parquet")
    with pytest.raises(DatasetError, match="random worlds"):
        with_map(dataset_config(load_dataset(random)), load_map(rect))


def test_a_map_dataset_is_not_written_as_csv(rect, tmp_path):
    with pytest.raises(DatasetError, match="Parquet"):
        write_dataset(_config(rect, runs=3), tmp_path / "a.csv")
    assert _files(tmp_path) == ["maps/rect.txt"]


def test_the_record_is_validated():
    good = dict(name="a.map", sha256="0" * 64, height=3, width=4, min_distance=1.0)
    assert DatasetMap.from_dict(good).to_dict() == good
    for key, value in (("sha256", "xyz"), ("height", 0), ("min_distance", 99.0), ("name", "")):
        with pytest.raises(ConfigError, match=f"map.{key}"):
            DatasetMap.from_dict({**good, key: value})
    with pytest.raises(ConfigError, match="map"):
        DatasetMap.from_dict({**good, "extra": 1})


# ----------------------------------------------------------------------------- dagger

def test_cli_dagger_on_a_map(rect, tmp_path, capsys):
    out = tmp_path / "dg"
    rc, stdout, err = run_main(capsys, "dagger", "--map", rect, "--runs", 6, "--eval-worlds", 5, "--iterations", 1,
                               "--model", "logreg", "--out", out)
    assert rc == 0, err
    assert {"metrics.json", "report.md", "iteration_0/manifest.json", "iteration_1/manifest.json"} <= set(_files(out))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["map"]["name"] == "rect.txt" and metrics["map"]["width"] == 31
    assert [it["episodes"] for it in metrics["iterations"]] == [5, 5]
    manifest = json.loads((out / "iteration_1" / "manifest.json").read_text())
    assert "rect.txt" in json.dumps(manifest)


def test_dagger_worlds_on_a_map_train_and_evaluate_on_disjoint_streams(rect, monkeypatch):
    import gridnav.dagger as dg
    from gridnav.dagger import DatasetLearner
    from gridnav.evaluate import eval_rng
    from gridnav.models import make_model

    config = DaggerConfig(train=_config(rect, runs=6, seed=4), iterations=0, eval_worlds=7, seed=4)
    seen = {}
    real = dg.run_episodes

    def spy(policy, worlds, *a, **k):
        seen.setdefault("eval", list(worlds))
        return real(policy, worlds, *a, **k)

    monkeypatch.setattr(dg, "run_episodes", spy)
    its = dagger(DatasetLearner(lambda: make_model("logreg", random_state=0), "dist+dir"), config)
    assert its[0].summary["episodes"] == 7
    sampler = MapSampler(load_map(rect))
    want = [sampler.draw(eval_rng(4, i), config.train.map.min_distance) for i in range(7)]
    assert [(w.start, w.goal) for w in seen["eval"]] == want  # the evaluation streams, on the map
    train = [(w.start, w.goal) for w in rebuild_worlds(config.train, range(6))]
    assert train != want[:6]


def test_a_learner_that_cannot_run_on_a_map_refuses(rect, tmp_path, capsys):
    from gridnav.models import make_model

    config = DaggerConfig(train=_config(rect, runs=3), iterations=0, eval_worlds=2)
    with pytest.raises(ConfigError, match="does not run on a map"):
        dagger(ClassifierLearner(lambda: make_model("logreg"), "egomap", "astar"), config)
    for extra in (["--model", "gru"], ["--features", "egomap"], ["--expert", "mapping"], ["--full-coverage"]):
        rc, stdout, err = run_main(capsys, "dagger", "--map", rect, "--runs", 3, "--iterations", 0, *extra,
                                   "--out", tmp_path / "x")
        assert rc == 2 and stdout == "" and len(err.splitlines()) == 1 and "Traceback" not in err, (extra, err)
    assert not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- bad input

def _bad_maps(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "in").mkdir()
    files = {"ragged.txt": "....\n...\n", "one.txt": "###\n#.#\n###\n", "apart.txt": "#.#\n###\n#.#\n",
             "header.map": "type hex\nheight 1\nwidth 2\nmap\n..\n"}
    for name, text in files.items():
        (tmp_path / "in" / name).write_text(text)
    return {**{n: tmp_path / "in" / n for n in files}, "missing": tmp_path / "in" / "nope.map"}


BAD = [("missing", "not a file"), ("ragged.txt", "ragged"), ("one.txt", "no two free cells"),
       ("apart.txt", "no two free cells"), ("header.map", "header")]


@pytest.mark.parametrize("name, words", BAD, ids=[b[0] for b in BAD])
@pytest.mark.parametrize("command", ["generate", "dagger"])
def test_bad_map_is_one_line_exit_2_and_no_output(tmp_path, capsys, name, words, command):
    maps = _bad_maps(tmp_path)
    out = tmp_path / "out" / ("d.parquet" if command == "generate" else "run")
    argv = [command, "--map", maps[name], "--out", out, "--runs", 4]
    rc, stdout, stderr = run_main(capsys, *argv, *(["--iterations", 0] if command == "dagger" else []))
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and stderr.startswith("gridnav: error:") and words in stderr, stderr
    assert "Traceback" not in stderr
    assert [f for f in _files(tmp_path) if not f.startswith("in/")] == []


@pytest.mark.parametrize("extra, words", [(["--size", 30], "--size"), (["--walls", 2], "--walls"),
                                          (["--preset", "paper-3k"], "--preset"), (["--format", "csv"], "--format"),
                                          (["--min-distance", 40], "min_distance")])
def test_generate_map_refuses_random_world_flags(rect, tmp_path, capsys, extra, words):
    rc, stdout, stderr = run_main(capsys, "generate", "--map", rect, "--runs", 3, *extra, "--out", tmp_path / "d.parquet")
    assert rc == 2 and stdout == "" and len(stderr.splitlines()) == 1 and words in stderr, stderr
    assert _files(tmp_path) == ["maps/rect.txt"]


def test_two_workers_on_a_large_map_do_not_block_the_pipe(tmp_path):
    """Each job of the local pool holds the map's record, not its cells (the workers hold the
    map), so a job of a large map never fills the pipe while its worker sends a result (which
    blocked both ends: run in a child process with a time limit)."""
    import subprocess
    import sys

    rng = np.random.default_rng(0)
    occ = rng.random((600, 600)) < 0.2
    path = tmp_path / "big.txt"
    path.write_text("\n".join("".join("#" if v else "." for v in row) for row in occ) + "\n")
    out = tmp_path / "two.parquet"
    code = ("import sys; from dataclasses import replace; from gridnav.maps import load_map; "
            "from gridnav.dataset import DatasetConfig, DatasetMap, write_dataset; "
            "c = DatasetConfig(runs=40, seed=3, workers=2, map=DatasetMap.of(load_map(sys.argv[1]))); "
            "write_dataset(c, sys.argv[2], chunk_runs=4)")
    done = subprocess.run([sys.executable, "-c", code, str(path), str(out)], capture_output=True, text=True,
                          timeout=240)
    assert done.returncode == 0, done.stderr
    one = generate_dataset(_config(path, runs=40, seed=3))
    pd.testing.assert_frame_equal(load_dataset(out), one, check_dtype=False)
