"""gridnav.mapeval and ``gridnav evaluate --map``: chunks sized by memory, the same episodes
whatever the chunk size, one chunk in memory at a time, rows streamed to a file that is there
only when complete, precision-aware reference lengths and the scenario file's map name."""

from __future__ import annotations

import gc
import json
import math
import weakref
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from gridnav.app.cli import main
from gridnav.evaluate import EvalConfig, Episode, ExpertPolicy, RandomPolicy, eval_rng, run_episodes, summarize
from gridnav.expert import astar_with_cost
from gridnav.maps import MIN_LENGTH_TOLERANCE, draw_world, load_map, load_scenarios
from gridnav.mapeval import (
    CELL_BYTES, MAP_EVAL_BUDGET, STEP_BYTES, ReferenceCheck, episode_rows_file, evaluate_map, iter_map_episodes,
    map_chunk, world_bytes,
)
from gridnav.parallel import InProcess
from gridnav.policies import Bug2Policy
from gridnav.world import GridWorld

DATA = Path(__file__).parent / "data" / "movingai"
RULE = "no-corner-cut"
CONFIG = EvalConfig(diagonal=RULE, trace=False)


def _arena():
    return load_map(DATA / "arena.map"), load_scenarios(DATA / "arena.map.scen")


def _old_rows(episodes, scens) -> pd.DataFrame:
    """The rows ``evaluate --map --episodes-out`` wrote from one list of every episode (the
    command before it streamed them), built the same way."""
    worlds = [e.world for e in episodes]
    return pd.DataFrame({"start_x": [w.start[0] for w in worlds], "start_y": [w.start[1] for w in worlds],
                         "goal_x": [w.goal[0] for w in worlds], "goal_y": [w.goal[1] for w in worlds],
                         "outcome": [e.outcome for e in episodes], "steps": [e.steps for e in episodes],
                         "path_length": [e.path_length for e in episodes],
                         "optimal_length": [e.optimal_cost for e in episodes],
                         "reference_length": [s.length for s in scens] if scens else np.nan})


# ----------------------------------------------------------------------------- chunk sizes

def test_the_chunk_follows_the_bytes_a_world_needs():
    assert world_bytes(49, 49) == CELL_BYTES * 49 * 49 + STEP_BYTES * 3 * 98
    assert map_chunk(8192, 8192) == 1  # the largest map: one world at a time
    assert map_chunk(2048, 2048) == MAP_EVAL_BUDGET // (CELL_BYTES * 2048**2 + STEP_BYTES * 3 * 4096) == 5
    assert map_chunk(32, 32) > 3000  # a small map: thousands in lockstep
    assert map_chunk(32, 32, budget=1) == 1
    assert map_chunk(49, 49, budget=7 * world_bytes(49, 49)) == 7
    per_world = world_bytes(256, 256)
    assert map_chunk(256, 256) * per_world <= MAP_EVAL_BUDGET < (map_chunk(256, 256) + 1) * per_world


# ----------------------------------------------------------------------------- chunk invariance

@pytest.mark.parametrize("policy", [ExpertPolicy(), RandomPolicy(5), Bug2Policy()], ids=lambda p: p.name)
def test_any_chunk_size_gives_the_episodes_of_one_lockstep_batch(policy):
    """Arena's 130 scenarios in chunks of 1, 7 and all of them: the same summary and the same
    rows, and those equal to the rows of the 130 episodes run together (the command before)."""
    gmap, scens = _arena()
    old = run_episodes(policy, [GridWorld(gmap.occupancy, s.start, s.goal) for s in scens], CONFIG)
    expected = _old_rows(old, scens)
    for budget in (1, 7 * world_bytes(49, 49), MAP_EVAL_BUDGET):
        parts = []
        result = evaluate_map(policy, gmap, CONFIG, scenarios=scens, budget=budget, rows=parts.append)
        assert result.chunk == {1: 1, MAP_EVAL_BUDGET: 130}.get(budget, 7)
        assert len(parts) == math.ceil(130 / result.chunk)
        pd.testing.assert_frame_equal(pd.concat([pd.DataFrame(p) for p in parts], ignore_index=True), expected)
        assert result.summary == summarize(old)


def test_drawn_worlds_are_those_of_the_evaluation_stream_in_any_chunk():
    """``worlds=N``: world i is draw_world(gmap, eval_rng(seed, i)) whatever the chunk size."""
    gmap, _ = _arena()
    worlds = [draw_world(gmap, eval_rng(3, i), RULE) for i in range(23)]
    old = run_episodes(RandomPolicy(1), worlds, CONFIG, seed=3)
    expected = _old_rows(old, None)
    for budget in (1, 4 * world_bytes(49, 49), MAP_EVAL_BUDGET):
        parts = []
        result = evaluate_map(RandomPolicy(1), gmap, CONFIG, worlds=23, seed=3, budget=budget, rows=parts.append)
        pd.testing.assert_frame_equal(pd.concat([pd.DataFrame(p) for p in parts], ignore_index=True), expected)
        assert result.summary == summarize(old, seed=3) and result.reference is None


def test_an_executor_runs_the_chunks_to_the_same_rows():
    gmap, scens = _arena()
    rows_here, rows_there = [], []
    evaluate_map(ExpertPolicy(), gmap, CONFIG, scenarios=scens, budget=40 * world_bytes(49, 49), rows=rows_here.append)
    evaluate_map(ExpertPolicy(), gmap, CONFIG, scenarios=scens, budget=40 * world_bytes(49, 49),
                 executor=InProcess(), rows=rows_there.append)
    for a, b in zip(rows_here, rows_there, strict=True):
        pd.testing.assert_frame_equal(pd.DataFrame(a), pd.DataFrame(b))


# ----------------------------------------------------------------------------- one chunk in memory

class _Watcher(ExpertPolicy):
    """The expert, noting at every reset (the start of a chunk) its worlds and how many
    Episode objects are alive."""

    def __init__(self):
        self.sizes, self.alive = [], []

    def reset(self, worlds, diagonal, first_index=0):
        gc.collect()
        self.sizes.append(len(worlds))
        self.alive.append(sum(isinstance(o, Episode) for o in gc.get_objects()))
        super().reset(worlds, diagonal, first_index)


def test_no_episode_of_an_earlier_chunk_is_alive_when_the_next_starts():
    gmap, scens = _arena()
    gc.collect()
    before = sum(isinstance(o, Episode) for o in gc.get_objects())
    policy = _Watcher()
    result = evaluate_map(policy, gmap, CONFIG, scenarios=scens, budget=9 * world_bytes(49, 49))
    assert policy.sizes == [9] * 14 + [4] and result.summary["episodes"] == 130
    assert policy.alive == [before] * 15  # each chunk starts with none of the earlier ones' episodes left


def test_the_generator_drops_a_chunk_once_the_caller_does():
    gmap, scens = _arena()
    refs = []
    for chunk in iter_map_episodes(ExpertPolicy(), gmap, CONFIG, scenarios=scens, budget=30 * world_bytes(49, 49)):
        gc.collect()
        assert all(r() is None for r in refs)  # every earlier chunk's episodes are gone
        assert len(chunk.episodes) == min(30, 130 - chunk.first)
        refs += [weakref.ref(e) for e in chunk.episodes]
        del chunk
    assert len(refs) == 130


# ----------------------------------------------------------------------------- rows on disk

@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_rows_written_chunk_by_chunk_equal_the_rows_of_one_batch(tmp_path, suffix):
    gmap, scens = _arena()
    old = run_episodes(Bug2Policy(), [GridWorld(gmap.occupancy, s.start, s.goal) for s in scens], CONFIG)
    out = tmp_path / f"rows{suffix}"
    with episode_rows_file(out) as write:
        evaluate_map(Bug2Policy(), gmap, CONFIG, scenarios=scens, budget=11 * world_bytes(49, 49), rows=write)
    if suffix == ".csv":
        ref = tmp_path / "old.csv"
        _old_rows(old, scens).to_csv(ref, index=False)
        assert out.read_bytes() == ref.read_bytes()
    else:
        import pyarrow.parquet as pq

        assert pq.ParquetFile(out).num_row_groups == 12
        pd.testing.assert_frame_equal(pd.read_parquet(out), _old_rows(old, scens))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name] + (["old.csv"] if suffix == ".csv" else []))


class _Breaks(ExpertPolicy):
    """The expert until its third chunk, which fails."""

    def __init__(self):
        self.resets = 0

    def reset(self, worlds, diagonal, first_index=0):
        self.resets += 1
        if self.resets == 3:
            raise KeyboardInterrupt
        super().reset(worlds, diagonal, first_index)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_an_interrupted_evaluation_leaves_no_rows_file(tmp_path, suffix):
    gmap, scens = _arena()
    out = tmp_path / f"rows{suffix}"
    written = []
    with pytest.raises(KeyboardInterrupt):
        with episode_rows_file(out) as write:
            evaluate_map(_Breaks(), gmap, CONFIG, scenarios=scens, budget=10 * world_bytes(49, 49),
                         rows=lambda r: (written.append(len(r["steps"])), write(r)))
    assert written == [10, 10] and list(tmp_path.iterdir()) == []  # two chunks were written, then nothing is left


def test_the_command_writes_the_rows_of_the_episodes_it_ran(tmp_path, capsys):
    """``evaluate --map arena.map --scen arena.map.scen --episodes-out``: the rows of the old
    command (one batch of 130 episodes), byte for byte; the JSON's counts and its chunk."""
    gmap, scens = _arena()
    out, js = tmp_path / "e.csv", tmp_path / "e.json"
    assert main(["evaluate", "--policy", "bug2", "--map", str(DATA / "arena.map"), "--scen",
                 str(DATA / "arena.map.scen"), "--episodes-out", str(out), "--json", str(js)]) == 0
    old = run_episodes(Bug2Policy(), [GridWorld(gmap.occupancy, s.start, s.goal) for s in scens], CONFIG)
    ref = tmp_path / "old.csv"
    _old_rows(old, scens).to_csv(ref, index=False)
    assert out.read_bytes() == ref.read_bytes()
    record = json.loads(js.read_text())
    assert record["episodes"] == 130 and record["chunk_worlds"] == 130 and record["reference_mismatches"] == 0
    assert "130 episodes on 49 x 49 cells (grid)" in capsys.readouterr().out


# ----------------------------------------------------------------------------- reference lengths

OPEN = "type octile\nheight 120\nwidth 120\nmap\n" + ("." * 120 + "\n") * 120


def _open_scen(tmp_path, fmt: str, name: str = "open.map", off: float = 0.0) -> tuple[Path, Path, list[float]]:
    """The open 120 x 120 map and scenarios on it whose lengths (60 + 50 sqrt 2 and the like)
    are printed with ``fmt``; the last one ``off`` longer, printed with 8 decimals."""
    m = tmp_path / "open.map"
    m.write_text(OPEN)
    occ = load_map(m).occupancy
    pairs = [((0, 0), (110, 50)), ((3, 7), (100, 90)), ((10, 20), (115, 21)), ((0, 119), (60, 10))]
    lines, exact = ["version 1"], []
    for k, (s, g) in enumerate(pairs):
        length = astar_with_cost(occ, s, g, RULE)[1]
        exact.append(length)
        text = f"{length + off:.8f}" if k == len(pairs) - 1 and off else fmt % length
        lines.append(f"0\t{name}\t120\t120\t{s[0]}\t{119 - s[1]}\t{g[0]}\t{119 - g[1]}\t{text}")
    scen = tmp_path / "open.map.scen"
    scen.write_text("\n".join(lines) + "\n")
    return m, scen, exact


def test_a_mismatch_is_a_difference_beyond_the_scenarios_own_tolerance():
    eps = [SimpleNamespace(optimal_cost=c) for c in (130.7106781, 10.0, 12.0)]
    scens = [SimpleNamespace(length=130.711, length_tolerance=5e-4),
             SimpleNamespace(length=10.04, length_tolerance=0.05), SimpleNamespace(length=12.01, length_tolerance=1e-4)]
    check = ReferenceCheck()
    check.add(eps, scens)
    assert (check.scenarios, check.mismatches) == (3, 1)  # only the one 0.01 off its 1e-4
    assert check.max_difference == pytest.approx(0.04)
    assert (check.tolerance_min, check.tolerance_max) == (1e-4, 0.05)


def test_a_length_off_by_a_hundredth_is_found_and_reported(tmp_path, capsys):
    m, scen, _ = _open_scen(tmp_path, "%.8f", off=0.01)
    js = tmp_path / "e.json"
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(scen), "--json", str(js)]) == 0
    r = json.loads(js.read_text())
    assert r["reference_mismatches"] == 1 and r["reference_max_difference"] == pytest.approx(0.01, abs=1e-8)
    assert r["reference_tolerance_min"] == r["reference_tolerance_max"] == MIN_LENGTH_TOLERANCE
    assert "4 scenarios; optimal length differs from the file's by more than its tolerance (0.0001) in 1; " \
           "largest difference 0.01" in capsys.readouterr().out


def test_lengths_printed_with_six_digits_match_within_their_precision(tmp_path):
    m, scen, exact = _open_scen(tmp_path, "%.6g")
    printed = [s.length for s in load_scenarios(scen)]
    assert max(abs(a - b) for a, b in zip(exact, printed)) > MIN_LENGTH_TOLERANCE  # a fixed 1e-4 would flag them
    js = tmp_path / "e.json"
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(scen), "--json", str(js)]) == 0
    r = json.loads(js.read_text())
    tolerances = [s.length_tolerance for s in load_scenarios(scen)]
    assert r["reference_mismatches"] == 0 and min(tolerances) >= 5e-4
    assert (r["reference_tolerance_min"], r["reference_tolerance_max"]) == (min(tolerances), max(tolerances))


# ----------------------------------------------------------------------------- the scenario file's map

def test_a_scenario_file_of_another_map_is_refused_unless_asked(tmp_path, capsys):
    m, scen, _ = _open_scen(tmp_path, "%.8f", name="other.map")
    js = tmp_path / "e.json"
    capsys.readouterr()
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(scen), "--json", str(js),
                 "--diagonal", RULE]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "4 of 4 scenarios are of the map 'other.map'" in err and "--scen-any-map" in err
    assert not js.exists()
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(scen), "--json", str(js),
                 "--scen-any-map"]) == 0
    assert json.loads(js.read_text())["reference_mismatches"] == 0
    m2, scen2, _ = _open_scen(tmp_path, "%.8f", name="maps/dao/open.map")  # a path in the file: its name counts
    assert main(["evaluate", "--policy", "expert", "--map", str(m2), "--scen", str(scen2), "--json", str(js)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen-any-map", "--worlds", "2"]) == 2  # no --scen
    assert capsys.readouterr().err.count("\n") == 1


def test_scenarios_of_another_size_are_one_line(tmp_path, capsys):
    m, scen, _ = _open_scen(tmp_path, "%.8f")
    small = tmp_path / "small.map"
    small.write_text("type octile\nheight 3\nwidth 5\nmap\n.....\n.....\n.....\n")
    capsys.readouterr()
    assert main(["evaluate", "--policy", "expert", "--map", str(small), "--scen", str(scen), "--scen-any-map",
                 "--diagonal", RULE, "--episodes-out", str(tmp_path / "r.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "120 x 120" in err and "5 x 3" in err and not (tmp_path / "r.csv").exists()
