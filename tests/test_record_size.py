"""What a recording's trail costs: each state logs only the stretch of path its move added, so
the stored trail points and the file grow linearly with the moves, while a view with the
recording's blueprint still draws the whole path so far at every step. Read back with Rerun's
own reader; files checked with ``rerun rrd verify``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rerun")

import gridnav  # noqa: E402,F401  (registers the environments)
from gridnav.envs import GRID_ENV_ID  # noqa: E402
from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes  # noqa: E402
from gridnav.world import GridWorld  # noqa: E402
from test_viz import _read_rrd, _rows, trail_up_to  # noqa: E402
from viz.env_recorder import RerunRecorder  # noqa: E402
from viz.record import record_episodes  # noqa: E402
from viz.scene import GRID_SUBSTEPS, build_tracks  # noqa: E402

RERUN = Path(sys.executable).with_name("rerun")


def _corridor(moves: int) -> GridWorld:
    """A 1 x (moves + 1) corridor, start at its west end and goal at its east end."""
    return GridWorld(np.zeros((1, moves + 1), dtype=bool), (0, 0), (moves, 0))


def _record(worlds, path: Path) -> list:
    cfg = EvalConfig()
    tracks = build_tracks(run_episodes(ExpertPolicy(), worlds, cfg), cfg, with_physics=False)
    record_episodes(tracks, path)
    res = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return tracks


def _trail_points(path: Path, prefix: str = "/episodes/0") -> tuple[int, list]:
    """(points stored for the trail, its rows (step, strips))."""
    chunks, _ = _read_rrd(path)
    rows = _rows(chunks[f"{prefix}/agent/trail"], "LineStrips3D:strips", "step")
    return sum(len(strip) for _, v in rows for strip in v), rows


def test_trail_points_and_file_grow_linearly_with_the_moves(tmp_path):
    stored, sizes = {}, {}
    for moves in (400, 800):
        path = tmp_path / f"m{moves}.rrd"
        (track,) = _record([_corridor(moves)], path)
        assert track.steps == moves and track.episode.outcome == "success"
        stored[moves], _ = _trail_points(path)
        sizes[moves] = path.stat().st_size
        # the start (twice, a strip of one point), then per move its start and its glide
        assert stored[moves] == 2 + (GRID_SUBSTEPS + 1) * moves
    assert stored[800] / stored[400] == pytest.approx(2.0, abs=0.01)
    assert sizes[800] / sizes[400] < 2.3, sizes  # the path so far at every step: ~4x


SNAKE = """
S.........
#########.
..........
.#########
........G.
"""


def test_the_trail_at_each_step_is_the_path_so_far(tmp_path):
    path = tmp_path / "snake.rrd"
    (track,) = _record([GridWorld.from_ascii(SNAKE)], path)
    assert track.steps > 25
    _, rows = _trail_points(path)
    for t in range(track.states):
        trail = trail_up_to(rows, t)[:, :2]
        assert len(trail) == 1 + GRID_SUBSTEPS * t
        # the agent's positions 0..t, the glide between them
        np.testing.assert_allclose(trail[::GRID_SUBSTEPS], track.positions[: t + 1], atol=1e-5)
        np.testing.assert_allclose(trail, track.trail_until(t), atol=1e-5)


def _history_overrides(path: Path) -> dict:
    """{entity path: sorted [(timeline, start kind, end kind, end value)]} of the visible time
    ranges the recording's blueprint sets on single entities (kinds: the names of the
    boundary union's members, e.g. Infinite, CursorRelative)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    out = {}
    for c in reader.stream(store=bp):
        b = c.to_record_batch()
        if "VisibleTimeRanges:ranges" not in b.schema.names or "/overrides/" not in c.entity_path:
            continue
        entity = "/" + c.entity_path.split("/overrides/", 1)[1].removesuffix("/visualizers")
        ranges = b.column("VisibleTimeRanges:ranges").values  # one row: a list of ranges
        start, end = (ranges.field("range").field(k) for k in ("start", "end"))
        kinds = [[u.type[code].name for code in u.type_codes.to_pylist()] for u in (start, end)]
        out[entity] = sorted(zip(ranges.field("timeline").to_pylist(), kinds[0], kinds[1], end.to_pylist()))
    return out


def test_the_blueprint_shows_the_trail_and_contacts_up_to_the_cursor(tmp_path):
    path = tmp_path / "two.rrd"
    _record([_corridor(5), GridWorld.from_ascii(SNAKE)], path)
    got = _history_overrides(path)
    for i in range(2):
        for entity in ("agent/trail", "agent/contacts"):
            ranges = got[f"/episodes/{i}/{entity}"]
            assert [r[0] for r in ranges] == ["sim_time", "step"]
            assert [r[1:] for r in ranges] == [("Infinite", "CursorRelative", 0)] * 2


def test_the_env_recorder_logs_one_segment_per_step(tmp_path):
    path = tmp_path / "env.rrd"
    env = RerunRecorder(gym.make(GRID_ENV_ID, size=8, max_steps=30, end_on_collision=False), path)
    rng = np.random.default_rng(1)
    env.reset(seed=3)
    positions = [env.unwrapped.position]
    while True:
        _, _, te, tr, _ = env.step(int(rng.integers(8)))
        positions.append(env.unwrapped.position)
        if te or tr:
            break
    env.close()
    res = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    _, rows = _trail_points(path)
    assert len(rows) == len(positions) > 5 and all(len(v[0]) == 2 for _, v in rows)
    np.testing.assert_allclose(trail_up_to(rows, len(positions) - 1)[1:, :2], positions[1:], atol=1e-5)
    np.testing.assert_allclose(rows[0][1][0][0][:2], positions[0], atol=1e-5)
    ranges = _history_overrides(path)["/episodes/0/agent/trail"]
    assert ranges == [("step", "Infinite", "CursorRelative", 0)]
