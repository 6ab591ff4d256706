"""`gridnav record` and `gridnav video` with `--map M --agent-radius-m R`: the episodes run on the
map inflated by the agent's radius (gridnav.inflation.InflatedWorld), and the recording and the
frames draw the raw map's obstacles and, apart, the zone the inflation adds."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from gridnav.inflation import InflatedWorld, inflate
from gridnav.maps import load_map
from test_cli import _files, run_main
from test_viz import RERUN, _decode, _read_rrd, _rgb_close, _rows
from viz.scene import COLORS, build_track, inflated_cells

FLAT = Path(__file__).resolve().parent / "data" / "ros" / "flat.yaml"  # 0.05 m a cell
RADIUS_M = 0.105  # 2.1 cells


def _cells(chunks, entity):
    """The set of (x, y) cells of the static Boxes3D centres of ``entity``."""
    rows = [v for _, v in _rows(chunks, "Boxes3D:centers")]
    assert len(rows) == 1, f"{entity}: {len(rows)} rows"
    pts = np.floor(np.array(rows[0], dtype=np.float64)[:, :2]).astype(int)
    return {(int(x), int(y)) for x, y in pts}


def _grid_cells(mask):
    ys, xs = np.nonzero(mask)
    return {(int(x), int(y)) for x, y in zip(xs, ys)}


def test_record_draws_the_raw_obstacles_and_the_inflated_zone_apart(tmp_path, capsys):
    out = tmp_path / "x.rrd"
    rc, stdout, err = run_main(capsys, "record", "--map", FLAT, "--agent-radius-m", RADIUS_M, "--episodes", 1,
                               "--out", out)
    assert rc == 0, err
    assert "agent radius 2.1 cells" in stdout
    res = subprocess.run([str(RERUN), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    raw = load_map(FLAT).occupancy
    zone = inflate(raw, RADIUS_M / 0.05) & ~raw
    assert zone.any()
    chunks, _ = _read_rrd(out)
    e = "/episodes/0/world"
    assert _cells(chunks[f"{e}/obstacles"], "obstacles") == _grid_cells(raw)
    assert _cells(chunks[f"{e}/inflated"], "inflated") == _grid_cells(zone)
    # flat tiles on the floor, translucent, in the inflated tint
    (half,) = [v for _, v in _rows(chunks[f"{e}/inflated"], "Boxes3D:half_sizes")]
    assert half[0][2] < 0.05
    (colors,) = [v for _, v in _rows(chunks[f"{e}/inflated"], "Boxes3D:colors")]
    rgba = int(colors[0]).to_bytes(4, "big")
    assert tuple(rgba[:3]) == COLORS["inflated"] and rgba[3] < 255
    # the episode's start and goal are free on the inflated grid
    for key in ("start", "goal"):
        (pos,) = [v for _, v in _rows(chunks[f"{e}/{key}"], "Points3D:positions")]
        x, y = (int(np.floor(c)) for c in pos[0][:2])
        assert not inflate(raw, RADIUS_M / 0.05)[y, x]


def test_record_in_physics_drives_a_disc_of_the_radius_on_the_map_inflated_as_evaluate_does(tmp_path, capsys):
    from physics import PhysicsConfig

    out = tmp_path / "x.rrd"
    rc, _, err = run_main(capsys, "record", "--map", FLAT, "--agent-radius-m", RADIUS_M, "--backend", "physics",
                          "--episodes", 1, "--out", out)
    assert rc == 0, err
    raw = load_map(FLAT).occupancy
    grown = inflate(raw, RADIUS_M / 0.05 + PhysicsConfig().settle_tolerance)
    chunks, _ = _read_rrd(out)
    e = "/episodes/0"
    (half,) = [v for _, v in _rows(chunks[f"{e}/agent/body"], "Ellipsoids3D:half_sizes")]
    assert half[0][0] == pytest.approx(RADIUS_M / 0.05)
    assert _cells(chunks[f"{e}/world/obstacles"], "obstacles") == _grid_cells(raw)
    assert _cells(chunks[f"{e}/world/inflated"], "inflated") == _grid_cells(grown & ~raw)


def test_record_without_a_radius_logs_no_inflated_zone(tmp_path, capsys):
    out = tmp_path / "x.rrd"
    rc, stdout, err = run_main(capsys, "record", "--map", FLAT, "--episodes", 1, "--out", out)
    assert rc == 0, err
    assert "agent radius" not in stdout
    chunks, _ = _read_rrd(out)
    assert "/episodes/0/world/inflated" not in chunks
    assert _cells(chunks["/episodes/0/world/obstacles"], "obstacles") == _grid_cells(load_map(FLAT).occupancy)


def test_track_of_an_inflated_world_keeps_the_grid_rays_of_its_occupancy():
    from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes

    raw = np.zeros((12, 12), dtype=bool)
    raw[5:7, 5:7] = True
    world = InflatedWorld.of(raw, (1, 1), (10, 10), 1.5)
    (ep,) = run_episodes(ExpertPolicy(), [world], EvalConfig(), seed=0)
    track = build_track(ep, with_physics=False)
    assert _grid_cells(raw) == {tuple(map(int, c)) for c in track.obstacles}
    assert {tuple(map(int, c)) for c in track.inflated} == _grid_cells(world.occupancy & ~raw)
    np.testing.assert_array_equal(inflated_cells(world), track.inflated)
    from viz.scene import grid_rays

    np.testing.assert_array_equal(track.grid.readings, grid_rays(world.occupancy, track.cells).readings)


def test_video_frames_show_the_inflated_tint(tmp_path, capsys):
    out = tmp_path / "x.mp4"
    rc, _, err = run_main(capsys, "video", "--map", FLAT, "--agent-radius-m", RADIUS_M, "--episodes", 1,
                          "--view", "topdown", "--width", 640, "--height", 512, "--out", out)
    assert rc == 0, err
    frames, codec, _ = _decode(out)
    assert codec == "h264" and frames
    px = frames[0].reshape(-1, 3)
    tinted = np.array([_rgb_close(p, COLORS["inflated"], 10) for p in px[::7]])
    assert tinted.sum() > 100
    assert _files(tmp_path) == ["x.mp4"]


@pytest.mark.parametrize("cmd, out", [("record", "x.rrd"), ("video", "x.mp4")])
def test_agent_radius_without_a_map_is_refused_in_one_line(cmd, out, tmp_path, capsys):
    rc, _, err = run_main(capsys, cmd, "--agent-radius-m", RADIUS_M, "--episodes", 1, "--out", tmp_path / out)
    assert rc == 2 and err.count("\n") == 1 and "--agent-radius-m: only with --map" in err, err
    assert _files(tmp_path) == []
