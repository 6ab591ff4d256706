"""gridnav.dataset: rows against rebuilt worlds, worker independence, seeding, files, presets."""

import json
import math

import numpy as np
import pandas as pd
import pytest

import gridnav
from gridnav import (
    ConfigError, DatasetConfig, WorldConfig, WorldGenerationError, astar, generate_dataset,
    grid_sensors, load_dataset, rebuild_world, save_dataset,
)
from gridnav.dataset import (
    COLUMNS, DTYPES, EXPERTS, PAPER_COLUMNS, PRESETS, dataset_config, expert_path, preset, run_rng,
    write_dataset,
)
from gridnav.errors import DatasetError
from gridnav.expert import optimal_moves
from gridnav.sensors import distance_to_goal, goal_direction
from gridnav_reference import MOVES, cost_to_go, optimal_mask_reference, ray_walk, reference_expert_move
from paper_reference import paper_reference_path

# One config per expert: the legacy reverse A*, the paper's (no-corner-cut, to cover the rule),
# and the default, bearing.
FREE_CFG = DatasetConfig(runs=600, world=WorldConfig(obstacle_prob=0.15, wall_count=2), seed=42, expert="astar-goal")
NCC_CFG = DatasetConfig(runs=400, world=WorldConfig(size=16, obstacle_prob=0.25, wall_count=1,
                                                    min_start_goal_distance=6.0,
                                                    diagonal="no-corner-cut"), seed=7, expert="paper")
BEARING_CFG = DatasetConfig(runs=300, world=WorldConfig(obstacle_prob=0.2, wall_count=2), seed=5)


@pytest.fixture(scope="module")
def free_df():
    return generate_dataset(FREE_CFG)


@pytest.fixture(scope="module")
def ncc_df():
    return generate_dataset(NCC_CFG)


@pytest.fixture(scope="module")
def bearing_df():
    return generate_dataset(BEARING_CFG)


@pytest.fixture(params=["free", "ncc", "bearing"])
def case(request, free_df, ncc_df, bearing_df):
    return {"free": (FREE_CFG, free_df), "ncc": (NCC_CFG, ncc_df), "bearing": (BEARING_CFG, bearing_df)}[request.param]


def expected_path(config, w):
    """The run's path by an implementation independent of the dataset kernel: gridnav's A*
    (astar-goal), the literal heapq reference of the paper's rules (paper), or the plain-Python
    expert of DESIGN.md walked from the start on scipy's distance field (bearing)."""
    rule = config.world.diagonal
    if config.expert == "astar-goal":
        return astar(w.occupancy, w.start, w.goal, rule)
    if config.expert == "paper":
        return paper_reference_path(w.occupancy, w.start, w.goal, rule)
    dist = cost_to_go(w.occupancy, w.goal, rule)
    path = [tuple(w.start)]
    while path[-1] != tuple(w.goal):
        dx, dy = MOVES[reference_expert_move(w.occupancy, dist, path[-1], w.goal, rule)]
        path.append((path[-1][0] + dx, path[-1][1] + dy))
    return path


# ----------------------------------------------------------------------------- the frame

def test_columns_and_dtypes(free_df):
    assert list(free_df.columns) == COLUMNS
    assert COLUMNS == ["timestamp", "run_id", "position_x", "position_y",
                       *[f"sensor_{i}" for i in range(8)], "distance_to_goal", "goal_direction",
                       "action", "optimal_actions"]
    assert {c: str(t) for c, t in free_df.dtypes.items()} == DTYPES
    assert free_df.index.equals(pd.RangeIndex(len(free_df)))


def test_timestamps_and_run_ids(case):
    config, df = case
    assert np.array_equal(df["timestamp"].to_numpy(), np.arange(len(df)))
    runs = df["run_id"].to_numpy()
    assert np.all(np.diff(runs) >= 0)  # run order
    assert np.array_equal(np.unique(runs), np.arange(config.runs))  # every run has >= 1 row


def test_metadata_attrs(free_df):
    meta = free_df.attrs["gridnav"]
    assert meta["config"] == FREE_CFG.to_dict()
    assert meta["seed"] == 42 and meta["gridnav_version"] == gridnav.__version__


def _split_runs(df):
    """{run_id: {column: numpy array}} without pandas per-group overhead."""
    cols = {c: df[c].to_numpy() for c in df.columns}
    runs = cols["run_id"]
    cuts = np.flatnonzero(np.diff(runs)) + 1
    out = {}
    for idx in np.split(np.arange(len(runs)), cuts):
        out[int(runs[idx[0]])] = {c: v[idx] for c, v in cols.items()}
    return out


def test_every_row_matches_its_rebuilt_world(case):
    """Positions are the expert's path (goal excluded, :func:`expected_path`), the action is the
    step it took, sensors and goal features are those of the rebuilt world, optimal_actions
    are its optimal moves."""
    config, df = case
    rule = config.world.diagonal
    groups = _split_runs(df)
    assert sorted(groups) == list(range(config.runs))
    sensor_cols = [f"sensor_{i}" for i in range(8)]
    for r in range(config.runs):
        rows = groups[r]
        w = rebuild_world(config, r)
        path = expected_path(config, w)
        pos = np.column_stack([rows["position_x"], rows["position_y"]]).astype(np.int64)
        assert [tuple(p) for p in pos.tolist()] == path[:-1], f"run {r}"
        steps = [MOVES.index((x1 - x0, y1 - y0)) for (x0, y0), (x1, y1) in zip(path[:-1], path[1:])]
        assert rows["action"].tolist() == steps, f"run {r}"
        sens = np.column_stack([rows[c] for c in sensor_cols]).astype(np.int64)
        assert np.array_equal(sens, grid_sensors(w.occupancy, pos)), f"run {r}"
        assert sens.tolist() == [ray_walk(w.occupancy, x, y) for x, y in pos.tolist()], f"run {r}"
        assert np.array_equal(rows["distance_to_goal"], distance_to_goal(pos, w.goal)), f"run {r}"
        assert np.array_equal(rows["goal_direction"], goal_direction(pos, w.goal)), f"run {r}"
        gx, gy = w.goal
        want_d = [math.hypot(gx - x, gy - y) for x, y in pos.tolist()]
        want_a = [math.atan2(gx - x, gy - y) % (2 * math.pi) for x, y in pos.tolist()]
        assert np.allclose(rows["distance_to_goal"], want_d, rtol=0, atol=1e-12)
        assert np.allclose(rows["goal_direction"], want_a, rtol=0, atol=1e-12)
        masks = optimal_moves(w.occupancy, w.goal, rule)
        assert rows["optimal_actions"].tolist() == masks[pos[:, 1], pos[:, 0]].tolist(), f"run {r}"


def test_optimal_actions_equal_scipy_reference(ncc_df):
    # Independent of gridnav.expert entirely, on the first 100 runs.
    rule = NCC_CFG.world.diagonal
    for r, rows in ncc_df[ncc_df["run_id"] < 100].groupby("run_id"):
        w = rebuild_world(NCC_CFG, int(r))
        want = optimal_mask_reference(w.occupancy, cost_to_go(w.occupancy, w.goal, rule), rule)
        xs, ys = rows["position_x"].to_numpy(), rows["position_y"].to_numpy()
        assert rows["optimal_actions"].tolist() == want[ys, xs].tolist()


@pytest.mark.parametrize("diagonal", ["free", "no-corner-cut"])
def test_action_always_within_optimal_actions(diagonal):
    config = DatasetConfig(runs=3000, world=WorldConfig(obstacle_prob=0.2, wall_count=3, diagonal=diagonal), seed=3)
    df = generate_dataset(config)
    act = df["action"].to_numpy().astype(np.int64)
    mask = df["optimal_actions"].to_numpy().astype(np.int64)
    assert act.min() >= 0 and act.max() <= 7
    assert np.all((mask >> act) & 1 == 1)
    assert set(np.unique(act).tolist()) == set(range(8))  # every direction is used somewhere


def test_path_lengths_and_costs_are_optimal(case):
    # Each run's recorded moves add up to the optimal cost (scipy) from its start.
    config, df = case
    rule = config.world.diagonal
    costs = np.where(np.isin(df["action"].to_numpy(), [1, 3, 5, 7]), math.sqrt(2.0), 1.0)
    per_run = pd.Series(costs).groupby(df["run_id"].to_numpy()).sum()
    for r in range(0, config.runs, 5):
        w = rebuild_world(config, r)
        d = cost_to_go(w.occupancy, w.goal, rule)
        assert abs(per_run[r] - d[w.start[1], w.start[0]]) <= 1e-9


# ----------------------------------------------------------------------------- determinism

def test_workers_do_not_change_the_frame(free_df):
    # 600 runs on 2 workers are split into 3 chunks of <= 256 runs, so chunking is exercised too.
    df2 = generate_dataset(DatasetConfig(runs=600, world=FREE_CFG.world, seed=42, workers=2, expert="astar-goal"))
    assert df2.equals(free_df)
    assert list(df2.dtypes) == list(free_df.dtypes)


def test_workers_do_not_change_the_frame_ncc(ncc_df):
    df3 = generate_dataset(DatasetConfig(runs=NCC_CFG.runs, world=NCC_CFG.world, seed=7, workers=3, expert="paper"))
    assert df3.equals(ncc_df)


def test_workers_do_not_change_the_frame_bearing(bearing_df):
    from dataclasses import replace

    assert generate_dataset(replace(BEARING_CFG, workers=2)).equals(bearing_df)


# ----------------------------------------------------------------------------- the experts

def test_bearing_label_is_closest_to_bearing_on_every_row(bearing_df):
    from gridnav.directions import closest_to_bearing

    want = closest_to_bearing(bearing_df["optimal_actions"].to_numpy(), bearing_df["goal_direction"].to_numpy())
    assert np.array_equal(bearing_df["action"].to_numpy(), want)
    assert np.all(bearing_df["optimal_actions"].to_numpy() > 0)


def test_experts_share_worlds_and_masks_and_differ_in_labels():
    """Same worlds, same number of rows per run (every optimal path has as many steps), the
    optimal_actions of a cell the same whoever visits it; the labels differ somewhere."""
    from dataclasses import replace

    base = DatasetConfig(runs=300, world=WorldConfig(obstacle_prob=0.15, wall_count=1), seed=11)
    frames = {e: generate_dataset(replace(base, expert=e)) for e in ("paper", "bearing", "astar-goal")}
    counts = {e: df.groupby("run_id").size().tolist() for e, df in frames.items()}
    assert counts["paper"] == counts["bearing"] == counts["astar-goal"]
    masks = {}
    for df in frames.values():
        for r, x, y, m in zip(df.run_id, df.position_x, df.position_y, df.optimal_actions):
            assert masks.setdefault((r, x, y), m) == m
    acts = {e: df["action"].to_numpy() for e, df in frames.items()}
    assert not np.array_equal(acts["paper"], acts["bearing"])
    assert not np.array_equal(acts["paper"], acts["astar-goal"])


@pytest.mark.parametrize("expert", EXPERTS)
def test_expert_path_is_the_path_a_dataset_run_labels(expert):
    """``expert_path`` (what `gridnav world` draws) is the cell sequence of the run's rows, for
    every expert, in worlds with walls and both diagonal rules."""
    for diagonal in ("free", "no-corner-cut"):
        config = DatasetConfig(runs=60, world=WorldConfig(wall_count=2, diagonal=diagonal), seed=5, expert=expert)
        df = generate_dataset(config)
        for run_id, rows in df.groupby("run_id"):
            w = rebuild_world(config, int(run_id))
            path = expert_path(w, expert, diagonal)
            assert path[-1] == w.goal
            assert path[:-1] == list(zip(rows.position_x.tolist(), rows.position_y.tolist())), (expert, run_id)


def test_same_seed_same_frame_other_seed_differs(free_df):
    again = generate_dataset(FREE_CFG)
    assert again.equals(free_df)
    other = generate_dataset(DatasetConfig(runs=600, world=FREE_CFG.world, seed=43, expert="astar-goal"))
    assert not other.equals(free_df)
    # Not merely shifted: the first runs' worlds differ.
    assert rebuild_world(FREE_CFG, 0) != rebuild_world(DatasetConfig(runs=600, world=FREE_CFG.world, seed=43), 0)


def test_prefix_property(free_df):
    # Run r depends only on (seed, r): a smaller dataset is a prefix of a bigger one.
    small = generate_dataset(DatasetConfig(runs=50, world=FREE_CFG.world, seed=42, expert="astar-goal"))
    n = len(small)
    assert small.equals(free_df.iloc[:n].reset_index(drop=True))
    assert free_df["run_id"].iloc[n] == 50


@pytest.mark.parametrize("seed", [0, 1, 42, 2**32 - 1, 2**32, 2**40 + 17, 2**63 - 1])
def test_run_rng_is_the_spawned_child(seed):
    children = np.random.SeedSequence(seed).spawn(5)
    for r in range(5):
        want = np.random.Generator(np.random.PCG64(children[r])).random(64)
        assert np.array_equal(run_rng(seed, r).random(64), want)


@pytest.mark.parametrize("seed", [2**32 + 5, 2**63 - 1])
def test_large_seeds_rebuild_the_dataset(seed):
    config = DatasetConfig(runs=30, world=WorldConfig(obstacle_prob=0.2, wall_count=1), seed=seed)
    df = generate_dataset(config)
    for r, rows in df.groupby("run_id"):
        w = rebuild_world(config, int(r))
        assert (rows["position_x"].iloc[0], rows["position_y"].iloc[0]) == w.start
        path = astar(w.occupancy, w.start, w.goal)
        assert len(rows) == len(path) - 1


def test_rebuild_world_is_generate_world_on_run_rng():
    from gridnav import generate_world

    for r in (0, 1, 599):
        assert rebuild_world(FREE_CFG, r) == generate_world(FREE_CFG.world, run_rng(42, r))


@pytest.mark.parametrize("run_id", [-1, 600, 10**6])
def test_rebuild_world_rejects_bad_run_id(run_id):
    with pytest.raises(ConfigError) as info:
        rebuild_world(FREE_CFG, run_id)
    assert info.value.field == "run_id"


def test_generation_failure_names_run_and_constraint():
    config = DatasetConfig(runs=3, world=WorldConfig(obstacle_prob=1.0, max_attempts=3))
    with pytest.raises(WorldGenerationError) as info:
        generate_dataset(config)
    msg = str(info.value)
    assert msg.startswith("run 0:") and "no free start and goal cells" in msg and "\n" not in msg


def test_progress_callback_reaches_total():
    calls = []
    generate_dataset(DatasetConfig(runs=700, seed=1, workers=2), progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1] == (700, 700)
    assert all(t == 700 for _, t in calls)
    done = [d for d, _ in calls]
    assert done == sorted(done)


# ----------------------------------------------------------------------------- files

def _bits(a):
    return np.asarray(a, dtype=np.float64).view(np.int64)


def _assert_lossless(back, df):
    assert list(back.columns) == COLUMNS
    assert {c: str(t) for c, t in back.dtypes.items()} == DTYPES
    assert back.equals(df)
    for c in ("distance_to_goal", "goal_direction"):  # bit for bit, not approximately
        assert np.array_equal(_bits(back[c]), _bits(df[c]))


def test_parquet_round_trip_lossless_with_metadata(free_df, tmp_path):
    path = save_dataset(free_df, tmp_path / "sub" / "d.parquet")
    assert path == tmp_path / "sub" / "d.parquet" and path.is_file()
    back = load_dataset(path)
    _assert_lossless(back, free_df)
    assert back.attrs["gridnav"] == free_df.attrs["gridnav"]
    assert dataset_config(back) == FREE_CFG
    import pyarrow.parquet as pq

    meta = json.loads(pq.read_schema(path).metadata[b"gridnav"])
    assert meta["config"] == FREE_CFG.to_dict()
    assert meta["seed"] == 42 and meta["gridnav_version"] == gridnav.__version__
    assert [p.name for p in path.parent.iterdir()] == ["d.parquet"]  # no temp file left


def test_csv_round_trip_lossless_with_paper_columns(ncc_df, tmp_path):
    path = save_dataset(ncc_df, tmp_path / "d.csv")
    header = path.read_text().splitlines()[0]
    assert header.split(",") == PAPER_COLUMNS + ["optimal_actions"]
    back = load_dataset(path)
    _assert_lossless(back, ncc_df)
    assert dataset_config(back) is None
    path2 = save_dataset(ncc_df, tmp_path / "d.txt", format="csv")
    _assert_lossless(pd.read_csv(path2).astype(DTYPES), ncc_df)


@pytest.mark.parametrize("fmt, name", [("parquet", "s.parquet"), ("csv", "s.csv")])
def test_write_dataset_one_run_per_chunk(tmp_path, fmt, name):
    config = DatasetConfig(runs=40, world=FREE_CFG.world, seed=5)
    path, rows = write_dataset(config, tmp_path / name, format=fmt, chunk_runs=1)
    want = generate_dataset(config)
    assert rows == len(want)
    _assert_lossless(load_dataset(path), want)


@pytest.mark.parametrize("fmt, name", [("parquet", "s.parquet"), ("csv", "s.csv")])
@pytest.mark.parametrize("chunk_runs", [7, 256])
def test_write_dataset_streaming_equals_generate(free_df, tmp_path, fmt, name, chunk_runs):
    path, rows = write_dataset(FREE_CFG, tmp_path / name, format=fmt, chunk_runs=chunk_runs)
    assert rows == len(free_df)
    back = load_dataset(path)
    _assert_lossless(back, free_df)
    if fmt == "parquet":
        assert dataset_config(back) == FREE_CFG
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_write_dataset_streaming_two_workers(free_df, tmp_path):
    config = DatasetConfig(runs=600, world=FREE_CFG.world, seed=42, workers=2, expert="astar-goal")
    path, rows = write_dataset(config, tmp_path / "w2.parquet", chunk_runs=50)
    _assert_lossless(load_dataset(path), free_df)


def test_format_inferred_from_suffix(free_df, tmp_path):
    save_dataset(free_df, tmp_path / "a.CSV")
    assert (tmp_path / "a.CSV").read_text().startswith("timestamp,run_id,")
    save_dataset(free_df, tmp_path / "b.data")
    assert (tmp_path / "b.data").read_bytes()[:4] == b"PAR1"


def test_save_rejects_unknown_format_folder_and_missing_columns(free_df, tmp_path):
    with pytest.raises(ConfigError) as info:
        save_dataset(free_df, tmp_path / "x.parquet", format="feather")
    assert info.value.field == "format"
    (tmp_path / "folder").mkdir()
    with pytest.raises(DatasetError, match="folder"):
        save_dataset(free_df, tmp_path / "folder")
    with pytest.raises(DatasetError, match="missing columns"):
        save_dataset(free_df.drop(columns=["action"]), tmp_path / "y.parquet")
    with pytest.raises(ConfigError):
        write_dataset(FREE_CFG, tmp_path / "z.parquet", format="xlsx")
    with pytest.raises(DatasetError, match="folder"):
        write_dataset(FREE_CFG, tmp_path / "folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]
    assert list((tmp_path / "folder").iterdir()) == []


def test_write_failure_leaves_nothing(tmp_path):
    config = DatasetConfig(runs=5, world=WorldConfig(obstacle_prob=1.0, max_attempts=2))
    with pytest.raises(WorldGenerationError):
        write_dataset(config, tmp_path / "out" / "d.parquet")
    assert list((tmp_path / "out").iterdir()) == []


def test_load_rejects_missing_and_foreign_files(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "nope.parquet")
    with pytest.raises(DatasetError, match="folder"):
        load_dataset(tmp_path)
    (tmp_path / "t.parquet").write_text("hello, not parquet\n")
    with pytest.raises(DatasetError, match="not a readable gridnav dataset"):
        load_dataset(tmp_path / "t.parquet")
    pd.DataFrame({"a": [1, 2]}).to_parquet(tmp_path / "other.parquet")
    with pytest.raises(DatasetError, match="missing columns"):
        load_dataset(tmp_path / "other.parquet")
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(DatasetError, match="missing columns"):
        load_dataset(tmp_path / "other.csv")


# ----------------------------------------------------------------------------- presets, config

def test_presets_are_table_2():
    assert set(PRESETS) == {"paper-3k", "paper-10k", "paper-10k-3walls"}
    assert {p.expert for p in PRESETS.values()} == {"paper"}
    assert DatasetConfig(runs=1).expert == "bearing"
    assert PRESETS["paper-3k"].runs == 3000 and PRESETS["paper-3k"].world.wall_count == 0
    assert PRESETS["paper-10k"].runs == 10000 and PRESETS["paper-10k"].world.wall_count == 0
    assert PRESETS["paper-10k-3walls"].runs == 10000 and PRESETS["paper-10k-3walls"].world.wall_count == 3
    for p in PRESETS.values():
        assert p.world.size == 20 and p.world.obstacle_prob == 0.1 and p.seed == 0
    assert preset("paper-3k") is PRESETS["paper-3k"]


def test_unknown_preset():
    with pytest.raises(ConfigError) as info:
        preset("paper-1k")
    assert info.value.field == "preset" and "paper-10k-3walls" in str(info.value)


def test_paper_3k_generates_3000_runs():
    df = generate_dataset(PRESETS["paper-3k"])
    assert df["run_id"].nunique() == 3000
    assert 8.0 < len(df) / 3000 < 16.0  # the paper: 35,452 rows / 3,000 runs = 11.8 per run


@pytest.mark.parametrize("field, value", [
    ("runs", 0), ("runs", -3), ("runs", 1.5), ("runs", "10"), ("runs", True), ("runs", None),
    ("seed", -1), ("seed", 2**63), ("seed", 1.0), ("seed", "0"),
    ("workers", 0), ("workers", -1), ("workers", 257), ("workers", 2.0),
    ("world", {"size": 20}), ("world", None),
    ("expert", "astar"), ("expert", None), ("expert", 0),
])
def test_dataset_config_bad_field(field, value):
    kw = {"runs": 10, field: value}
    with pytest.raises(ConfigError) as info:
        DatasetConfig(**kw)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":")


def test_dataset_config_dict_round_trip():
    for expert in ("paper", "bearing", "astar-goal"):
        c = DatasetConfig(runs=12, world=WorldConfig(size=9, min_start_goal_distance=3.0), seed=2**40, workers=2,
                          expert=expert)
        assert c.to_dict()["expert"] == expert
        assert DatasetConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_metadata_without_expert_loads_as_the_legacy_expert(tmp_path):
    # A file written before the field: its config names no expert; it was made by astar-goal.
    import pyarrow.parquet as pq

    from gridnav.dataset import METADATA_KEY

    config = DatasetConfig(runs=5, seed=3, expert="astar-goal")
    path = save_dataset(generate_dataset(config), tmp_path / "old.parquet")
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    del meta["config"]["expert"]
    pq.write_table(table.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode()}), path)
    loaded = dataset_config(load_dataset(path))
    assert loaded.expert == "astar-goal" and loaded == config


def test_cli_expert_flag_generate_and_info(tmp_path, capsys):
    from gridnav.app.cli import main

    rc = main(["generate", "--runs", "20", "--expert", "astar", "--out", str(tmp_path / "x.parquet")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "expert" in err and "bearing" in err
    assert not (tmp_path / "x.parquet").exists()
    for args, want in (([], "bearing"), (["--expert", "astar-goal"], "astar-goal"), (["--preset", "paper-3k"], "paper")):
        out = tmp_path / f"{want}.parquet"
        assert main(["generate", "--runs", "20", *args, "--out", str(out)]) == 0
        assert dataset_config(load_dataset(out)).expert == want
        capsys.readouterr()
        assert main(["info", str(out)]) == 0
        assert f"expert {want}" in capsys.readouterr().out.splitlines()
