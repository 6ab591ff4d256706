"""`gridnav record --map` and `gridnav video --map`: recordings and videos of episodes on map
files (a ROS map_server map, rectangular and large MovingAI maps), read back with Rerun's own
tools and decoded with PyAV; bad map files refused in one line with nothing written."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_rng, run_episodes
from gridnav.maps import draw_world, load_map
from test_cli import _files, run_main
from test_viz import RERUN, _decode, _read_rrd, _rgb_close, _rows
from viz.camera import TopDown
from viz.scene import COLORS
from viz.snapshot import recorded_track
from viz.video import VideoConfig

DATA = Path(__file__).resolve().parent / "data"
ROS = DATA / "ros" / "office.yaml"  # 24 x 14 cells, unknown cells, negate: 0


def _movingai(path: Path, occ_rows: list[str]) -> Path:
    """A MovingAI .map of ``occ_rows`` (row 0 the top; '@' blocked, '.' free)."""
    head = f"type octile\nheight {len(occ_rows)}\nwidth {len(occ_rows[0])}\nmap\n"
    path.write_text(head + "\n".join(occ_rows) + "\n")
    return path


def _expected_worlds(gmap, n: int, backend: str = "grid", seed: int = 0):
    rule = EvalConfig(backend=backend).expert_rule
    return [draw_world(gmap, eval_rng(seed, i), rule) for i in range(n)]


# ----------------------------------------------------------------------------- record

@pytest.mark.parametrize("backend", ["grid", "physics"])
def test_record_on_a_ros_map_verifies_and_holds_the_maps_h_x_w(backend, tmp_path, capsys):
    out = tmp_path / "office.rrd"
    rc, stdout, err = run_main(capsys, "record", "--map", ROS, "--episodes", 2, "--backend", backend, "--out", out)
    assert rc == 0, err
    assert f"(expert, {backend}, on office.yaml (24 x 14))" in stdout
    res = subprocess.run([str(RERUN), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert _files(tmp_path) == ["office.rrd"]
    gmap = load_map(ROS)
    assert (gmap.height, gmap.width) == (14, 24) and gmap.occupancy[::-1][1, 20]  # the unknown corner: blocked
    chunks, _ = _read_rrd(out)
    for i, want in enumerate(_expected_worlds(gmap, 2, backend)):
        half = _rows(chunks[f"/episodes/{i}/world/floor"], "Boxes3D:half_sizes")[0][1][0]
        assert half[:2] == pytest.approx([12.0, 7.0])  # W / 2, H / 2
        back = recorded_track(out, i)  # the world rebuilt from the recording's values alone
        assert back.episode.world.occupancy.shape == (14, 24)
        np.testing.assert_array_equal(back.episode.world.occupancy, gmap.occupancy)
        assert (back.episode.world.start, back.episode.world.goal) == (want.start, want.goal)
        assert f"/episodes/{i}/agent/rays/physics" in chunks  # both ray sets, on either backend


def test_record_on_a_large_rectangular_map(tmp_path, capsys):
    rows = _large_rows()
    out = tmp_path / "big.rrd"
    rc, _, err = run_main(capsys, "record", "--map", _movingai(tmp_path / "big.map", rows), "--episodes", 1,
                          "--out", out)
    assert rc == 0, err
    assert subprocess.run([str(RERUN), "rrd", "verify", str(out)], capture_output=True).returncode == 0
    back = recorded_track(out, 0)
    assert back.episode.world.occupancy.shape == (len(rows), len(rows[0]))
    assert len(back.obstacles) == sum(r.count("@") for r in rows)


# ----------------------------------------------------------------------------- video

def _large_rows(W: int = 320, H: int = 200) -> list[str]:
    """A W x H map: random blocks at 20 %, an empty 40 x 40 room at columns 10..49, rows
    10..49 from the top, and a long wall."""
    rng = np.random.default_rng(4)
    occ = rng.random((H, W)) < 0.2
    occ[10:50, 10:50] = False
    occ[120, 30:300] = True
    return ["".join("@" if c else "." for c in r) for r in occ]


def _view_box(frame, band):
    """(x0, y0, x1, y1) of the pixels below the band that are not the background colour."""
    view = frame[band:].astype(int)
    bg = np.array(COLORS["background"][::-1])
    ys, xs = np.nonzero(np.abs(view - bg).max(axis=2) > 12)
    return xs.min(), ys.min(), xs.max(), ys.max()


def test_video_of_a_rectangular_map_decodes_with_its_frames_and_aspect(tmp_path, capsys):
    rows = ["." * 40] * 12
    rows[3] = "." * 5 + "@" * 25 + "." * 10
    path = _movingai(tmp_path / "wide.map", rows)  # 40 x 12 cells
    out = tmp_path / "wide.mp4"
    rc, stdout, err = run_main(capsys, "video", "--map", path, "--episodes", 1, "--view", "topdown",
                               "--width", 320, "--height", 240, "--out", out)
    assert rc == 0, err
    assert "on wide.map (40 x 12)" in stdout
    cfg = VideoConfig(view="topdown", width=320, height=240)
    (ep,) = run_episodes(ExpertPolicy(), _expected_worlds(load_map(path), 1), EvalConfig(), seed=0)
    frames, codec, _ = _decode(out)
    assert codec == "h264" and len(frames) == ep.steps + 1 + cfg.hold_frames
    assert all(f.shape == (240, 320, 3) for f in frames)
    x0, y0, x1, y1 = _view_box(frames[0], cfg.band)
    td = TopDown.fit(40, 12, 320, 240 - cfg.band)
    # the map's floor spans 40 x 12 cells of td.scale pixels, inside a 2 px border: wide, not square
    w, h = x1 - x0 - 4, y1 - y0 - 4
    assert abs(w - 40 * td.scale) <= 3 and abs(h - 12 * td.scale) <= 3
    assert w / h == pytest.approx(40 / 12, rel=0.05)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wide.map", "wide.mp4"]


def test_video_of_a_large_map_keeps_its_frame_size(tmp_path, capsys):
    """A 320 x 200 map in a 640 x 448 frame: under 2 pixels a cell, no cell lines over the
    floor, the goal still a visible marker, every frame the configured size."""
    rows = _large_rows()
    path = _movingai(tmp_path / "big.map", rows)
    out = tmp_path / "big.mp4"
    rc, _, err = run_main(capsys, "video", "--map", path, "--episodes", 1, "--view", "topdown", "--width", 640,
                          "--height", 448, "--out", out)
    assert rc == 0, err
    frames, _, _ = _decode(out)
    assert frames and all(f.shape == (448, 640, 3) for f in frames)
    cfg = VideoConfig(view="topdown", width=640, height=448)
    ((_, w, h),) = cfg.view_sizes()
    td = TopDown.fit(320, 200, w, h)
    assert td.scale < 2
    first = frames[0][cfg.band:]  # the agent at the start, the goal's marker uncovered
    # the empty room (cells x 10..49, y from the top 10..49) is bare floor: no lines drawn over it
    (cx0, cy0), (cx1, cy1) = td.project([[14, 200 - 14], [46, 200 - 46]]).astype(int)
    room = first[cy0:cy1, cx0:cx1].reshape(-1, 3)
    bare = np.abs(room.astype(int) - np.array(COLORS["floor"][::-1])).max(axis=1) <= 10
    assert bare.mean() >= 0.8  # (the agent's rays or path may cross it)
    # the goal marker is still a few pixels wide (viz.layers.MARKER_MIN_PX) although a cell is under 2 px
    goal = _expected_worlds(load_map(path), 1)[0].goal
    gx, gy = td.project([[goal[0] + 0.5, goal[1] + 0.5]])[0]
    ring = first[int(round(gy)) - 1:int(round(gy)) + 2, int(round(gx)) - 1:int(round(gx)) + 2].reshape(-1, 3)
    assert any(_rgb_close(p, COLORS["goal"], 40) for p in ring)


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("cmd, out", [("record", "x.rrd"), ("video", "x.mp4")])
@pytest.mark.parametrize("name, content, says", [
    ("missing.map", None, "is not a file"),
    ("bad.map", "type octile\nheight 3\nwidth 4\nmap\n....\n..\n....\n", "row 2 has 2 cells"),
    ("short.map", "type octile\nheight 3\nwidth 4\nmap\n....\n", "truncated"),
    ("room.yaml", "image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n", "not there"),
    ("walled.txt", "#.#\n###\n", "no start and goal"),
])
def test_bad_map_is_one_line_exit_2_and_no_file(cmd, out, name, content, says, tmp_path, capsys):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    before = _files(tmp_path)
    rc, stdout, err = run_main(capsys, cmd, "--map", path, "--episodes", 1, "--out", tmp_path / "o" / out)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("gridnav: error:") and says in err, err
    assert name in err
    assert _files(tmp_path) == before  # no output file, no temporary left


@pytest.mark.parametrize("cmd, out", [("record", "x.rrd"), ("video", "x.mp4")])
def test_map_with_walls_or_as_its_own_output_is_refused(cmd, out, tmp_path, capsys):
    rc, _, err = run_main(capsys, cmd, "--map", ROS, "--walls", 2, "--out", tmp_path / out)
    assert rc == 2 and err.count("\n") == 1 and "--walls" in err
    target = tmp_path / f"m{Path(out).suffix}"
    target.write_text("type octile\nheight 1\nwidth 2\nmap\n..\n")
    rc, _, err = run_main(capsys, cmd, "--map", target, "--out", target)
    assert rc == 2 and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]
    assert target.read_text().startswith("type octile")


def test_physics_rays_of_episodes_sharing_a_map_are_those_of_a_fresh_twin():
    """viz.scene reuses one pymunk twin for the episodes of one map: the rays are the ones a
    twin built for each world casts, and another occupancy gets its own twin."""
    import physics
    from gridnav import GridWorld
    from viz.scene import physics_rays

    gmap = load_map(ROS)
    worlds = _expected_worlds(gmap, 3)
    other = GridWorld(np.zeros((5, 7), bool), (0, 0), (6, 4))
    noisy = physics.PhysicsConfig(sensor_noise_std=0.2)  # the same draws as a fresh twin's, too
    for w, cfg in [(w, c) for c in (physics.PhysicsConfig(), noisy) for w in worlds + [other] + worlds[:1]]:
        free = np.argwhere(~w.occupancy)[:, ::-1][:12] + 0.5
        got = physics_rays(w, free, cfg)
        rng, act = physics.noise_streams(0, 0)
        want = physics.PhysicsWorld(w, cfg, rng=rng, actuation_rng=act).sensor_rays(free)
        np.testing.assert_array_equal(got.readings, np.asarray(want.readings).reshape(-1, 8))
        np.testing.assert_array_equal(got.ends, np.asarray(want.hit_points).reshape(-1, 8, 2))
