"""gridnav.maps: MovingAI maps and scenarios, ROS map_server maps, images and ASCII maps, small
files of each format written here, and the files they must refuse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from gridnav.errors import MapError
from gridnav.expert import astar_with_cost
from gridnav.maps import load_map, load_scenarios

# 5 columns x 3 rows; row 0 is the top (north)
MAP = "type octile\nheight 3\nwidth 5\nmap\n..@..\n.T@..\nS...G\n"


def _write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data) if isinstance(data, bytes) else p.write_text(data)
    return p


def test_a_movingai_map_is_rectangular_north_up_with_its_cell_rules(tmp_path):
    m = load_map(_write(tmp_path, "a.map", MAP))
    assert (m.source, m.width, m.height) == ("movingai", 5, 3)
    want = np.array([[0, 0, 1, 0, 0], [0, 1, 1, 0, 0], [0, 0, 0, 0, 0]], dtype=bool)[::-1]  # S and G passable
    np.testing.assert_array_equal(m.occupancy, want)
    assert m.occupancy[2, 2] and not m.occupancy[0, 0]  # (x, y) = (2, 0) from the top is y = 2 here


def test_a_scenario_file_in_gridnavs_frame_and_its_lengths_reproduced_by_the_expert(tmp_path):
    """Lengths use cost 1 and sqrt(2) without cutting corners (gridnav's no-corner-cut rule);
    the values here are worked by hand, to the file format's 8 decimals."""
    m = load_map(_write(tmp_path, "a.map", MAP))
    # file (x, row): (0,2) -> (4,2) along the bottom row: 4. (0,0) -> (4,0) goes round the wall
    # at x = 2 through the bottom row, no diagonal past the T at (1,1) or the wall's foot
    # (2,1): (0,1) (0,2) (1,2) (2,2) (3,2) then one diagonal to (4,1) and up: 6 + sqrt(2)
    scen = _write(tmp_path, "a.map.scen", "version 1\n"
                  "0\ta.map\t5\t3\t0\t2\t4\t2\t4.00000000\n"
                  "0\ta.map\t5\t3\t0\t0\t4\t0\t7.41421356\n")
    s = load_scenarios(scen)
    assert [(x.start, x.goal) for x in s] == [((0, 0), (4, 0)), ((0, 2), (4, 2))]
    assert s[1].length == pytest.approx(6 + math.sqrt(2), abs=1e-8)
    for sc in s:
        _, cost = astar_with_cost(m.occupancy, sc.start, sc.goal, "no-corner-cut")
        assert abs(cost - sc.length) <= 1e-8, (sc, cost)


def test_a_ros_map_with_unknown_cells_and_negate(tmp_path):
    # pixels: 0 (black), 254 (white), 205 (map_server's unknown grey); 3 rows x 4 columns
    px = np.array([[254, 254, 0, 205], [254, 0, 254, 254], [205, 254, 254, 254]], dtype=np.uint8)
    Image.fromarray(px).save(tmp_path / "m.pgm")
    yaml = "image: m.pgm\nresolution: 0.05\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    m = load_map(_write(tmp_path, "m.yaml", yaml))
    assert (m.source, m.resolution, m.origin, m.width, m.height) == ("ros", 0.05, (-1.0, -2.0, 0.0), 4, 3)
    np.testing.assert_array_equal(m.occupancy[::-1], px != 254)  # black and unknown blocked
    free = load_map(tmp_path / "m.yaml", unknown_blocked=False)
    np.testing.assert_array_equal(free.occupancy[::-1], px == 0)
    neg = load_map(_write(tmp_path, "n.yaml", yaml.replace("negate: 0", "negate: 1")))
    np.testing.assert_array_equal(neg.occupancy[::-1], px >= 205)  # white is occupied, grey 205/255 = 0.80 too


def test_a_png_image_and_an_ascii_map(tmp_path):
    px = np.array([[255, 0], [255, 255], [10, 255]], dtype=np.uint8)
    Image.fromarray(px).save(tmp_path / "i.png")
    np.testing.assert_array_equal(load_map(tmp_path / "i.png").occupancy[::-1], px < 128)
    a = load_map(_write(tmp_path, "a.txt", "#..\nS.G\n"))
    np.testing.assert_array_equal(a.occupancy, [[False, False, False], [True, False, False]])


@pytest.mark.parametrize("name, text, words", [
    ("truncated.map", MAP.rsplit("\n", 2)[0] + "\n", "truncated"),
    ("header.map", MAP.replace("type octile", "type hex"), "header"),
    ("ragged.map", MAP.replace("..@..\n", "..@.\n"), "row 1 has 4 cells"),
    ("cells.map", MAP.replace("..@..", "..#.."), "'#'"),
    ("huge.map", "type octile\nheight 100000\nwidth 5\nmap\n", "100000"),
    ("noimage.yaml", "image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "'gone.pgm'"),
    ("badres.yaml", "image: m.pgm\nresolution: fast\n", "'resolution'"),
    ("bad.scen", "version 1\n0\ta.map\t5\t3\t0\t2\n", "6 fields"),
    ("outside.scen", "version 1\n0\ta.map\t5\t3\t0\t7\t4\t2\t4\n", "outside"),
    ("noversion.scen", "0\ta.map\t5\t3\t0\t2\t4\t2\t4\n", "version 1"),
    ("ragged.txt", "#..\n#.\n", "ragged"),
])
def test_a_bad_map_file_is_one_line_naming_it(tmp_path, name, text, words):
    p = _write(tmp_path, name, text)
    with pytest.raises(MapError, match=words) as e:
        (load_scenarios if name.endswith(".scen") else load_map)(p)
    assert name in str(e.value) and "\n" not in str(e.value)


def test_a_file_that_is_not_an_image(tmp_path):
    with pytest.raises(MapError, match="not a readable PNG or PGM"):
        load_map(_write(tmp_path, "x.png", b"not a png at all"))


def test_evaluate_on_a_map_runs_one_episode_per_scenario(tmp_path, capsys):
    """`gridnav evaluate --map M --scen S`: the expert reproduces every reference length (0
    mismatches) and succeeds everywhere; one planted wrong length is counted; the rows."""
    import json

    import pandas as pd

    from gridnav.app.cli import main

    m = _write(tmp_path, "a.map", MAP)
    good = "version 1\n0\ta.map\t5\t3\t0\t2\t4\t2\t4.00000000\n1\ta.map\t5\t3\t0\t0\t4\t0\t7.41421356\n"
    scen = _write(tmp_path, "a.map.scen", good)
    js, rows = tmp_path / "e.json", tmp_path / "e.csv"
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--scen", str(scen), "--json", str(js),
                 "--episodes-out", str(rows)]) == 0
    assert "the diagonal rule is no-corner-cut" in capsys.readouterr().err
    record = json.loads(js.read_text())
    assert record["reference_mismatches"] == 0 and record["success_rate"] == 1.0 and record["episodes"] == 2
    df = pd.read_csv(rows)
    assert list(df.outcome) == ["success", "success"] and list(df.start_y) == [0, 2]  # rows 2 and 0 of the file
    np.testing.assert_allclose(df.optimal_length, df.reference_length, atol=1e-8)
    _write(tmp_path, "a.map.scen", good + "0\ta.map\t5\t3\t4\t0\t0\t2\t5.0\n")
    assert main(["evaluate", "--policy", "bug2", "--map", str(m), "--scen", str(scen), "--json", str(js)]) == 0
    assert json.loads(js.read_text())["reference_mismatches"] == 1
    capsys.readouterr()
    assert main(["evaluate", "--policy", "expert", "--scen", str(scen)]) == 2  # --scen needs its --map
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["evaluate", "--policy", "expert", "--map", str(m), "--worlds", "4", "--seed", "3",
                 "--json", str(js), "--episodes-out", str(rows)]) == 0  # worlds drawn on the map
    assert json.loads(js.read_text())["episodes"] == 4 and "reference_mismatches" not in json.loads(js.read_text())
    assert len(pd.read_csv(rows)) == 4


@pytest.mark.parametrize("map_name, scen_name, width, height, count", [
    ("arena.map", "arena.map.scen", 49, 49, 130),
    ("random-32-32-20.map", "random-32-32-20-random-1.scen", 32, 32, 409),
])
def test_a_real_movingai_map_every_reference_length_reproduced(map_name, scen_name, width, height, count):
    """Real benchmark maps and their scenarios (tests/data/movingai): arena (Dragon Age:
    Origins, 49 x 49, 130 scenarios) and random-32-32-20 (MAPF benchmark random-obstacle map,
    32 x 32, 409 scenarios of scen-random/random-32-32-20-random-1.scen). The expert's optimal
    length equals every reference length within 1e-7 (measured: 1.6e-8 and 1.0e-8 at most; the
    files print 8 decimals of the benchmark's own sums), far inside the 1e-4 of
    ``reference_mismatches``, and it succeeds in every scenario."""
    from pathlib import Path

    from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes
    from gridnav.world import GridWorld

    data = Path(__file__).parent / "data" / "movingai"
    m, scens = load_map(data / map_name), load_scenarios(data / scen_name)
    assert (m.width, m.height, len(scens)) == (width, height, count)
    eps = run_episodes(ExpertPolicy(), [GridWorld(m.occupancy, s.start, s.goal) for s in scens],
                       EvalConfig(diagonal="no-corner-cut"))
    assert [e.outcome for e in eps] == ["success"] * count
    assert max(abs(e.optimal_cost - s.length) for e, s in zip(eps, scens)) < 1e-7


def test_the_random_map_lengths_need_the_no_corner_cut_rule():
    """random-32-32-20's reference lengths tell the diagonal rules apart: letting diagonals cut
    corners shortens most of them (332 of 409 differ by more than 1e-4), so the 0 mismatches
    above are evidence for the rule, not a coincidence of an open map."""
    from pathlib import Path

    data = Path(__file__).parent / "data" / "movingai"
    m = load_map(data / "random-32-32-20.map")
    scens = load_scenarios(data / "random-32-32-20-random-1.scen")
    off = [abs(astar_with_cost(m.occupancy, s.start, s.goal, "free")[1] - s.length) > 1e-4 for s in scens]
    assert sum(off) == 332


def test_worlds_drawn_on_a_map_are_connected_far_apart_and_seeded(tmp_path):
    from pathlib import Path

    from gridnav.maps import draw_world

    m = load_map(Path(__file__).parent / "data" / "movingai" / "arena.map")
    for seed in range(20):
        w = draw_world(m, np.random.default_rng(seed), "no-corner-cut")
        assert math.dist(w.start, w.goal) >= 49 / 4 and not m.occupancy[w.start[1], w.start[0]]
        _, cost = astar_with_cost(m.occupancy, w.start, w.goal, "no-corner-cut")
        assert math.isfinite(cost)
        again = draw_world(m, np.random.default_rng(seed), "no-corner-cut")
        assert (again.start, again.goal) == (w.start, w.goal)
    closed = load_map(_write(tmp_path, "c.txt", "#.#\n###\n#.#\n"))
    with pytest.raises(MapError, match="no start and goal"):
        draw_world(closed, np.random.default_rng(0), min_distance=1.0)


def test_cli_world_on_a_map(capsys):
    from pathlib import Path

    from gridnav.app.cli import main

    m = Path(__file__).parent / "data" / "movingai" / "arena.map"
    assert main(["world", "--map", str(m), "--seed", "4", "--diagonal", "no-corner-cut"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 50 and all(len(row) == 49 for row in out[:49]) and out[49].startswith("start (")
    assert "".join(out[:49]).count("S") == 1 and "".join(out[:49]).count("G") == 1
