"""Recordings and video: real .rrd files read back with Rerun's own tools, real mp4s decoded
with PyAV, pixels checked against an independent camera model."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gridnav import ConfigError, GridWorld, WorldConfig
from gridnav.app.cli import main
from gridnav.evaluate import EvalConfig, ExpertPolicy, RandomPolicy, eval_worlds, run_episodes
from viz.record import RecordConfig, episode_files, record_episodes
from gridnav.sensors import grid_sensors
from viz.camera import Camera
from viz.layers import shade
from viz.render import FrameState, Renderer
from viz.scene import COLORS, DIRS, build_tracks, grid_rays, wall_mask
from viz.video import (
    VideoConfig, camera_for, frame_count, render_frame, render_frames, topdown_for, view_origin, write_video,
)

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).with_name("rerun")

# One isolated obstacle at (6, 3), a 4-cell wall at y = 6, and a clear run from S to G.
MAP = """
..........
..........
..........
..####....
..........
..........
......#...
..........
.S......G.
..........
"""


@pytest.fixture(scope="module")
def world():
    return GridWorld.from_ascii(MAP)


@pytest.fixture(scope="module")
def tracks(world):
    """The hand-built world and two random ones, driven by the expert on both backends."""
    worlds = [world] + eval_worlds(WorldConfig(size=12, wall_count=1, wall_max_len=6, min_start_goal_distance=5),
                                   2, seed=5)
    out = []
    for backend in ("grid", "physics"):
        cfg = EvalConfig(backend=backend)
        out += build_tracks(run_episodes(ExpertPolicy(), worlds, cfg), cfg)
    return out


def _rgb_close(pixel_bgr, rgb, tol):
    return np.all(np.abs(pixel_bgr[::-1].astype(int) - np.asarray(rgb, int)) <= tol)


# ----------------------------------------------------------------------------- scene

def test_wall_cells_are_straight_runs_of_three(world):
    m = wall_mask(world.occupancy)
    assert m.sum() == 4 and m[6, 2:6].all()
    assert world.occupancy[3, 6] and not m[3, 6]


def test_grid_rays_end_on_the_face_of_the_first_blocked_cell(world):
    r = grid_rays(world.occupancy, [(6, 1)])  # below the single obstacle at (6, 3)
    assert r.readings[0, 0] == 1  # N: one free cell, then (6, 3)
    np.testing.assert_allclose(r.ends[0, 0], (6.5, 3.0))  # the obstacle's south face
    np.testing.assert_allclose(r.ends[0, 4], (6.5, 0.0))  # S: the world's edge
    np.testing.assert_allclose(r.ends[0, 2], (10.0, 1.5))  # E: the edge


def test_rays_stop_at_an_obstacle_or_the_edge(tracks):
    for t in tracks:
        occ = t.episode.world.occupancy
        h, w = occ.shape
        for rays in (t.grid, t.physics):
            unit = DIRS / np.linalg.norm(DIRS, axis=1)[:, None]
            beyond = rays.ends + 1e-6 * unit[None]
            before = rays.ends - 1e-6 * unit[None]
            x, y = np.floor(beyond[..., 0]).astype(int), np.floor(beyond[..., 1]).astype(int)
            outside = (x < 0) | (y < 0) | (x >= w) | (y >= h)
            blocked = np.zeros_like(outside)
            blocked[~outside] = occ[y[~outside], x[~outside]]
            # a diagonal line touching a corner stops there without entering the cell
            bx, by = np.floor(before[..., 0]).astype(int), np.floor(before[..., 1]).astype(int)
            corner = np.isclose(rays.ends, np.round(rays.ends)).all(axis=-1)
            assert np.all(outside | blocked | corner)
            assert np.all((bx >= 0) & (by >= 0) & (bx < w) & (by < h))


def test_episode_readings_are_the_logged_readings(tracks):
    for t in tracks:
        seen = np.array(t.episode.sensors)
        own = t.own_rays().readings[:-1]
        np.testing.assert_array_equal(seen, own)


def test_physics_rays_read_like_the_grid_sensors_at_cell_centres(tracks):
    """At a cell centre a physics ray along an axis reads exactly what the grid sensor reads; a
    diagonal one stops at the first blocked corner it touches, so it reads a whole number of
    cells, never more than the grid's, and ends ``reading + 0.5`` move lengths from the centre."""
    checked = corner_stops = 0
    for t in tracks:
        occ = t.episode.world.occupancy
        at_centre = np.all(np.abs(t.positions - (t.cells + 0.5)) < 1e-9, axis=1)
        grid = grid_sensors(occ, t.cells[at_centre]).astype(np.float64)
        phys = t.physics.readings[at_centre]
        np.testing.assert_array_equal(phys[:, 0::2], grid[:, 0::2])
        diag = phys[:, 1::2]
        np.testing.assert_array_equal(diag, np.round(diag))
        assert np.all(diag <= grid[:, 1::2])
        ends = t.physics.origins[at_centre][:, None, :] + (phys + 0.5)[:, :, None] * DIRS[None]
        np.testing.assert_allclose(t.physics.ends[at_centre], ends, atol=1e-9)
        checked += int(at_centre.sum())
        corner_stops += int((diag < grid[:, 1::2]).sum())
    assert checked >= sum(t.states for t in tracks) // 2
    assert corner_stops > 0  # these worlds do have diagonal rays that stop at a corner


def test_physics_motion_is_smooth_in_sim_time(tracks):
    t = next(t for t in tracks if t.backend == "physics")
    assert np.all(np.diff(t.times) > 0)
    assert np.all(np.diff(t.sub_times) >= -1e-12)
    assert len(t.sub_positions) > 2 * t.steps  # several sub-steps per move
    jumps = np.linalg.norm(np.diff(np.vstack([t.positions[:1], t.sub_positions]), axis=0), axis=1)
    assert jumps.max() <= 0.3 + 1e-9  # no sub-step travels more than the agent radius


# ----------------------------------------------------------------------------- recordings

def _read_rrd(path):
    """{entity path: [(static, RecordBatch)]} and the number of blueprints, via Rerun's reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out = {}
    for c in reader.stream():
        out.setdefault(c.entity_path, []).append((c.is_static, c.to_record_batch()))
    return out, len(reader.blueprints())


def _rows(chunks, component, need_index=None):
    """Per-row values of ``component`` over an entity's chunks (rows with ``need_index`` only)."""
    rows = []
    for _, b in chunks:
        if component not in b.schema.names:
            continue
        if need_index is not None and need_index not in b.schema.names:
            continue
        idx = b.column(need_index).to_pylist() if need_index else [None] * b.num_rows
        for i, v in zip(idx, b.column(component).to_pylist()):
            rows.append((i, v))
    return rows


@pytest.fixture(scope="module")
def rrd(tracks, tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "episodes.rrd"
    assert record_episodes(tracks, path) == [path]
    return path


def test_rrd_passes_rerun_verify(rrd):
    res = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert not list(rrd.parent.glob(".*part*"))


def test_rrd_print_lists_the_entity_tree(rrd):
    res = subprocess.run([str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    for e in ("world/obstacles", "agent/rays/grid", "agent/rays/physics", "expert/path", "agent/body"):
        assert f"/episodes/0/{e} " in res.stdout


def test_rrd_carries_a_default_blueprint(rrd, tracks):
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    views = {}
    for c in reader.stream(store=bp):
        b = c.to_record_batch()
        kind = [n for n in b.schema.names if n.endswith("ViewBlueprint:class_identifier")]
        origin = [n for n in b.schema.names if n.endswith("ViewBlueprint:space_origin")]
        if kind and origin:
            views[b.column(origin[0]).to_pylist()[0][0]] = b.column(kind[0]).to_pylist()[0][0]
    for i in range(len(tracks)):
        p = f"/episodes/{i}"
        assert views[p] == "3D" and views[p + "/log"] == "TextLog"
        assert views[p + "/sensors/grid"] == views[p + "/sensors/physics"] == "TimeSeries"
    res = subprocess.run([str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True)
    assert "make_active: true, make_default: true" in res.stdout


def test_rrd_holds_one_position_and_eight_rays_per_step(rrd, tracks):
    chunks, blueprints = _read_rrd(rrd)
    assert blueprints == 1
    for i, t in enumerate(tracks):
        p = f"/episodes/{i}"
        for e in ("world/obstacles", "agent/rays/grid", "agent/rays/physics", "expert/path"):
            assert p + "/" + e in chunks
        # the sphere: one position per state on `step` (steps 0..T), resting on the floor
        body = _rows(chunks[p + "/agent/body"], "Ellipsoids3D:centers", "step")
        assert [s for s, _ in body] == list(range(t.states))
        centres = np.array([v[0] for _, v in body])
        np.testing.assert_allclose(centres[:, :2], t.positions, atol=1e-5)
        half = _rows(chunks[p + "/agent/body"], "Ellipsoids3D:half_sizes")
        np.testing.assert_allclose(centres[:, 2], half[0][1][0][2], atol=1e-6)  # z = radius: on the floor
        # more positions on sim_time alone: the sub-steps
        subs = _rows(chunks[p + "/agent/body"], "Ellipsoids3D:centers", "sim_time")
        assert len(subs) == t.states + len(t.sub_positions)
        for backend, rays in (("grid", t.grid), ("physics", t.physics)):
            strips = _rows(chunks[f"{p}/agent/rays/{backend}"], "LineStrips3D:strips", "step")
            assert [s for s, _ in strips] == list(range(t.states))
            assert all(len(v) == 8 for _, v in strips)
            ends = np.array([[seg[1][:2] for seg in v] for _, v in strips])
            np.testing.assert_allclose(ends, rays.ends, atol=1e-4)
            hits = _rows(chunks[f"{p}/agent/rays/{backend}/hits"], "Points3D:positions", "step")
            assert all(len(v) == 8 for _, v in hits)
            series = _rows(chunks[f"{p}/sensors/{backend}"], "Scalars:scalars", "step")
            np.testing.assert_allclose([v for _, v in series], rays.readings)  # one series per sensor
            names = _rows(chunks[f"{p}/sensors/{backend}"], "SeriesLines:names")
            assert names[0][1] == [f"{backend} {d}" for d in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")]
        log = _rows(chunks[p + "/log"], "TextLog:text", "step")
        assert len(log) == t.states and log[-1][1][0].startswith(f"outcome: {t.episode.outcome}")


def test_rrd_world_is_static_unit_cubes_in_two_colours(rrd, tracks, world):
    chunks, _ = _read_rrd(rrd)
    (static, b), = [c for c in chunks["/episodes/0/world/obstacles"]]
    assert static
    centres = np.array(b.column("Boxes3D:centers").to_pylist()[0])
    colours = np.array(b.column("Boxes3D:colors").to_pylist()[0], dtype=np.uint32)
    ys, xs = np.nonzero(world.occupancy)
    np.testing.assert_allclose(np.sort(centres[:, 0] * 100 + centres[:, 1]), np.sort((xs + 0.5) * 100 + ys + 0.5))
    np.testing.assert_allclose(centres[:, 2], 0.5)
    assert np.array(b.column("Boxes3D:half_sizes").to_pylist()[0]) == pytest.approx(np.array([[0.5, 0.5, 0.5]]))
    wall = wall_mask(world.occupancy)[ys, xs]
    assert len(set(colours[wall])) == 1 and len(set(colours[~wall])) == 1 and colours[wall][0] != colours[~wall][0]


def test_recording_read_back_draws_the_same_picture(rrd, tracks):
    """The scene rebuilt from the .rrd alone (obstacles, path, agent, both ray sets) renders
    pixel for pixel like the episode it was recorded from."""
    from viz.snapshot import recording_frame

    i = next(k for k, t in enumerate(tracks) if t.backend == "physics" and t.disagree.any())
    t = tracks[i]
    s = int(np.argmax(t.disagree.any(axis=1)))
    img = recording_frame(rrd, i, s, 320, 240)
    assert img.shape == (240, 320, 3)
    cfg = VideoConfig(view="3d", width=320, height=276, rays="both")  # 276 - its 36-px text band = 240
    own = Renderer(cfg).render_view(FrameState.at(t, s, final=False), "3d")
    assert own.shape == img.shape
    assert np.array_equal(own, img)


def test_files_layout_writes_one_recording_each(tracks, tmp_path):
    files = record_episodes(tracks[:2], tmp_path / "run.rrd", RecordConfig(layout="files"))
    assert files == episode_files(tmp_path / "run.rrd", 2) and all(f.exists() for f in files)
    chunks, _ = _read_rrd(files[1])
    assert "/world/obstacles" in chunks and "/agent/rays/physics" in chunks
    assert not (tmp_path / "run.rrd").exists()


def test_failed_recording_leaves_nothing(tracks, tmp_path):
    import copy

    bad = copy.copy(tracks[0])
    bad.physics = copy.copy(bad.physics)
    bad.physics.ends = bad.physics.ends[:, :3]  # wrong shape: logging raises midway
    out = tmp_path / "x.rrd"
    out.write_bytes(b"previous")
    with pytest.raises(Exception):
        record_episodes([tracks[1], bad], out)
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.rrd"]


# ----------------------------------------------------------------------------- video

def _decode(path):
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = [f.to_ndarray(format="bgr24") for f in c.decode(s)]
        return frames, s.codec_context.name, s.codec_context.pix_fmt


def _top_level_boxes(path):
    data = Path(path).read_bytes()
    boxes, i = [], 0
    while i + 8 <= len(data):
        size = int.from_bytes(data[i:i + 4], "big")
        boxes.append(data[i + 4:i + 8].decode("latin1"))
        if size == 1:
            size = int.from_bytes(data[i + 8:i + 16], "big")
        if size < 8:
            break
        i += size
    return boxes


def test_mp4_decodes_to_the_expected_frames(tracks, tmp_path):
    cfg = VideoConfig(view="both", width=320, height=160, fps=12, frames_per_step=2, hold_frames=3)
    info = write_video(tracks[:2], tmp_path / "v.mp4", cfg)
    expected = sum(t.steps * 2 + 1 + 3 for t in tracks[:2])
    frames, codec, pix = _decode(tmp_path / "v.mp4")
    assert info.frames == expected == len(frames) == frame_count(tracks[:2], cfg)
    assert codec == "h264" and pix == "yuv420p" and info.codec == "h264"
    assert all(f.shape == (160, 320, 3) for f in frames)
    boxes = _top_level_boxes(tmp_path / "v.mp4")
    assert boxes.index("moov") < boxes.index("mdat")  # faststart
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_frames_on_disk_match_the_rendered_frames(tracks, tmp_path):
    cfg = VideoConfig(view="3d", width=256, height=192, hold_frames=0, crf=12)
    raw = list(render_frames(tracks[:1], cfg))
    write_video(tracks[:1], tmp_path / "v.mp4", cfg)
    decoded, _, _ = _decode(tmp_path / "v.mp4")
    assert len(decoded) == len(raw)
    assert np.mean([np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(raw, decoded)]) < 3.0


@pytest.fixture(scope="module")
def single(tracks):
    return tracks[0]  # the hand-built world, grid backend


def test_topdown_obstacle_centre_has_the_obstacle_colour(single, tmp_path):
    cfg = VideoConfig(view="topdown", width=320, height=320, hold_frames=0, frames_per_step=1)
    td = topdown_for(single, cfg)
    ox, oy = view_origin(cfg, "topdown")
    frame = render_frame(single, 0, cfg)
    for cell, key in (((6, 3), "obstacle"), ((3, 6), "wall")):
        u, v = td.project([[cell[0] + 0.5, cell[1] + 0.5]])[0]
        # independently: the world spans [0, 10] cells, north up, centred in the view
        s = min(320 - 12, 320 - cfg.band - 12) / 10
        assert u == pytest.approx((320 - 10 * s) / 2 - 0.5 + (cell[0] + 0.5) * s)
        px = frame[int(round(v)) + oy, int(round(u)) + ox]
        assert _rgb_close(px, COLORS[key], 0)
    write_video([single], tmp_path / "t.mp4", cfg)
    decoded, _, _ = _decode(tmp_path / "t.mp4")
    u, v = td.project([[6.5, 3.5]])[0]
    assert _rgb_close(decoded[0][int(round(v)) + oy, int(round(u)) + ox], COLORS["obstacle"], 12)


def _look_at_project(eye, target, fov_deg, width, height, points):
    """The expected pixels, from the camera's parameters alone (OpenCV's projectPoints)."""
    import cv2

    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y points down: right-handed (x, y, z) camera frame
    R = np.stack([x, y, z])
    f = height / 2 / math.tan(math.radians(fov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    rvec, _ = cv2.Rodrigues(R)
    uv, _ = cv2.projectPoints(np.asarray(points, float).reshape(-1, 1, 3), rvec, -R @ eye, K, None)
    return uv.reshape(-1, 2)


def test_camera_projection_matches_an_independent_pinhole():
    cam = Camera(eye=(5.0, -10.0, 10.0), target=(5.0, 5.0, 0.0), fov=40.0, width=400, height=300)
    # the target sits on the optical axis: the principal point
    np.testing.assert_allclose(cam.project([[5, 5, 0]])[0][0], (199.5, 149.5), atol=1e-9)
    # a point one unit east of the target, at the same depth, lies f / depth pixels to the right
    d = math.sqrt(15**2 + 10**2)
    f = 150 / math.tan(math.radians(20))
    np.testing.assert_allclose(cam.project([[6, 5, 0]])[0][0], (199.5 + f / d, 149.5), atol=1e-9)
    corners = np.array([[x, y, z] for x in (3, 4) for y in (2, 3) for z in (0, 1)], float)
    np.testing.assert_allclose(cam.project(corners)[0],
                               _look_at_project(cam.eye, cam.target, 40, 400, 300, corners), atol=1e-6)


def test_3d_cube_corner_and_top_face_land_on_their_pixels(single, tmp_path):
    cfg = VideoConfig(view="3d", width=480, height=400, hold_frames=0)
    cam = camera_for(single, cfg)
    ox, oy = view_origin(cfg, "3d")
    frame = render_frame(single, 0, cfg)
    x, y = 6, 3  # the isolated cube
    top = np.array([[x, y, 1], [x + 1, y, 1], [x + 1, y + 1, 1], [x, y + 1, 1]], float)
    uv = _look_at_project(cam.eye, cam.target, cam.fov, cam.width, cam.height, top)
    np.testing.assert_allclose(cam.project(top)[0], uv, atol=1e-6)
    top_colour = np.rint(np.array(COLORS["obstacle"]) * shade((0, 0, 1)))
    centre = _look_at_project(cam.eye, cam.target, cam.fov, cam.width, cam.height, [[x + 0.5, y + 0.5, 1]])[0]
    assert _rgb_close(frame[int(round(centre[1])) + oy, int(round(centre[0])) + ox], top_colour, 1)
    # the far top corner is on the cube's outline: just inside is the top face, just outside the floor
    depth = cam.project(top)[1]
    k = int(np.argmax(depth))
    corner = uv[k]
    inward = (centre - corner) / np.linalg.norm(centre - corner)
    inside = np.rint(corner + 3 * inward).astype(int)
    outside = np.rint(corner - 3 * inward).astype(int)
    assert _rgb_close(frame[inside[1] + oy, inside[0] + ox], top_colour, 1)
    assert not _rgb_close(frame[outside[1] + oy, outside[0] + ox], top_colour, 40)
    write_video([single], tmp_path / "c.mp4", cfg)
    decoded, _, _ = _decode(tmp_path / "c.mp4")
    assert _rgb_close(decoded[0][int(round(centre[1])) + oy, int(round(centre[0])) + ox], top_colour, 12)


def test_3d_sphere_is_drawn_where_the_agent_is(single):
    cfg = VideoConfig(view="3d", width=480, height=400, hold_frames=0)
    cam = camera_for(single, cfg)
    ox, oy = view_origin(cfg, "3d")
    frame = render_frame(single, 2, cfg)
    p = single.positions[2]
    (u, v), = cam.project([[p[0], p[1], single.radius]])[0]
    b, g, r = frame[int(round(v)) + oy, int(round(u)) + ox].astype(int)
    ar, ag, ab = COLORS["agent"]
    assert abs(r / max(b, 1) - ar / ab) < 0.35 and b > g  # purple, shaded


def test_render_view_is_that_view_of_the_frame(tracks):
    """The renderer's public one-view call draws exactly the pixels the whole frame has there."""
    t = next(t for t in tracks if t.backend == "physics")
    cfg = VideoConfig(view="both", width=320, height=200, rays="both")
    r = Renderer(cfg)
    assert r.views == ("topdown", "3d")
    state = FrameState.at(t, 2)
    frame = r.render(state).copy()
    for (view, w, h) in cfg.view_sizes():
        x, y = view_origin(cfg, view)
        part = r.render_view(state, view)
        assert part.shape == (h, w, 3)
        assert np.array_equal(part, frame[y:y + h, x:x + w])
    assert not np.array_equal(frame[cfg.band:, :160], frame[cfg.band:, 160:])
    with pytest.raises(ConfigError, match="view"):
        Renderer(VideoConfig(view="topdown", width=160, height=128)).render_view(state, "3d")


def test_sphere_radius_is_the_physics_agent_radius(world):
    import physics

    cfg = EvalConfig(backend="grid")
    ep = run_episodes(ExpertPolicy(), [world], cfg)
    (plain,) = build_tracks(ep, cfg, with_physics=False)
    assert plain.radius == physics.PhysicsConfig().agent_radius
    small = EvalConfig(backend="physics", options=physics.PhysicsConfig(agent_radius=0.2))
    (t,) = build_tracks(run_episodes(ExpertPolicy(), [world], small), small)
    assert t.radius == 0.2


def test_opencv_fallback_writes_a_playable_file(tracks, tmp_path):
    """Without PyAV (hidden from the import system in a child process) the OpenCV writer
    takes over with a warning; the file decodes to the expected frames."""
    out = tmp_path / "fallback.mp4"
    code = f"""
import logging, sys
sys.modules["av"] = None  # `import av` now raises ImportError
logging.basicConfig(level=logging.WARNING)
from gridnav import GridWorld
from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes
from viz.scene import build_tracks
from viz.video import VideoConfig, write_video
w = GridWorld.from_ascii({MAP!r})
cfg = EvalConfig()
t = build_tracks(run_episodes(ExpertPolicy(), [w], cfg), cfg)
info = write_video(t, {str(out)!r}, VideoConfig(view="topdown", width=160, height=128, hold_frames=2))
print(info.frames, info.codec)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    n, codec = res.stdout.split()
    assert codec == "mpeg4" and "PyAV is not installed" in res.stderr
    frames, dec, _ = _decode(out)
    assert len(frames) == int(n) == tracks[0].steps + 1 + 2 and dec == "mpeg4"
    assert frames[0].shape == (128, 160, 3)


def test_failed_video_leaves_nothing(tracks, tmp_path):
    import copy

    bad = copy.copy(tracks[0])
    bad.grid = copy.copy(bad.grid)
    bad.grid.ends = bad.grid.ends[:, :3]  # wrong shape: rendering fails after the first episode
    with pytest.raises(Exception):
        write_video([tracks[1], bad], tmp_path / "v.mp4", VideoConfig(width=160, height=128))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kw", [dict(view="side"), dict(width=641), dict(height=0), dict(fps=0), dict(fps=-2.5),
                                dict(rays="sonar"), dict(encoder="gif"), dict(frames_per_step=0),
                                dict(preset="warp"), dict(azimuth=float("nan")), dict(elevation="58"),
                                dict(fov=5), dict(crf=52), dict(width=True), dict(hold_frames=1.0)])
def test_bad_video_config_names_the_field(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        VideoConfig(**kw)


def test_video_config_keeps_numbers_in_their_canonical_type():
    c = VideoConfig(width=np.int64(320), height=np.int64(160), fps=np.float32(12.5), elevation=45)
    assert (type(c.width), type(c.height), type(c.fps), type(c.elevation)) == (int, int, float, float)
    assert (c.width, c.height, c.fps, c.elevation) == (320, 160, 12.5, 45.0)


@pytest.mark.parametrize("kw", [dict(layout="flat"), dict(blueprint_tabs=0), dict(blueprint_tabs=True),
                                dict(blueprint_tabs=2.0), dict(application_id="")])
def test_bad_record_config_names_the_field(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        RecordConfig(**kw)


# ----------------------------------------------------------------------------- CLI and example

def test_cli_record_and_video(tmp_path, capsys):
    assert main(["record", "--episodes", "2", "--backend", "physics", "--seed", "3", "--out",
                 str(tmp_path / "r" / "x.rrd")]) == 0
    assert "rerun " in capsys.readouterr().out
    assert main(["video", "--episodes", "1", "--policy", "random", "--view", "3d", "--fps", "5", "--width",
                 "160", "--height", "128", "--out", str(tmp_path / "x.mp4")]) == 0
    frames, codec, _ = _decode(tmp_path / "x.mp4")
    assert codec == "h264" and frames[0].shape == (128, 160, 3)
    res = subprocess.run([str(RERUN), "rrd", "verify", str(tmp_path / "r" / "x.rrd")], capture_output=True)
    assert res.returncode == 0


@pytest.mark.parametrize("argv", [
    ["record", "--out", "{tmp}"],
    ["video", "--out", "{tmp}"],
    ["video", "--view", "sideways", "--out", "{tmp}/x.mp4"],
    ["record", "--backend", "mujoco", "--out", "{tmp}/x.rrd"],
    ["video", "--backend", "mujoco", "--out", "{tmp}/x.mp4"],
    ["video", "--fps", "0", "--out", "{tmp}/x.mp4"],
    ["video", "--fps", "-3", "--out", "{tmp}/x.mp4"],
    ["record", "--episodes", "0", "--out", "{tmp}/x.rrd"],
    ["video", "--episodes", "-1", "--out", "{tmp}/x.mp4"],
    ["record", "--layout", "flat", "--out", "{tmp}/x.rrd"],
    ["video", "--width", "321", "--out", "{tmp}/x.mp4"],
])
def test_cli_bad_input_is_one_line_and_exit_2(argv, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gridnav: error:")
    assert list(tmp_path.iterdir()) == []


def test_cli_out_under_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    for cmd, name in (("record", "x.rrd"), ("video", "x.mp4")):
        assert main([cmd, "--out", str(tmp_path / "afile" / name)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is a file" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_example_runs_headless(tmp_path):
    env = dict(os.environ, GRIDNAV_EXAMPLE_WIDTH="320", GRIDNAV_EXAMPLE_HEIGHT="160")
    res = subprocess.run([sys.executable, str(REPO / "examples" / "record_and_video.py"), str(tmp_path), "1"],
                         capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "episodes.rrd").exists() and (tmp_path / "episodes.mp4").exists()
    frames, _, _ = _decode(tmp_path / "episodes.mp4")
    assert frames[0].shape == (160, 320, 3)


@pytest.mark.slow
def test_many_random_episodes_record_and_render(tmp_path):
    """A heavier mix: random and expert policies, walls, both backends, every frame encoded."""
    worlds = eval_worlds(WorldConfig(wall_count=3), 6, seed=11)
    tracks = []
    for backend in ("grid", "physics"):
        cfg = EvalConfig(backend=backend)
        for policy in (ExpertPolicy(), RandomPolicy(2)):
            tracks += build_tracks(run_episodes(policy, worlds, cfg), cfg)
    record_episodes(tracks, tmp_path / "m.rrd")
    res = subprocess.run([str(RERUN), "rrd", "verify", str(tmp_path / "m.rrd")], capture_output=True)
    assert res.returncode == 0
    chunks, _ = _read_rrd(tmp_path / "m.rrd")
    for i, t in enumerate(tracks):
        assert len(_rows(chunks[f"/episodes/{i}/agent/body"], "Ellipsoids3D:centers", "step")) == t.states
    cfg = VideoConfig(width=320, height=160, hold_frames=1, frames_per_step=3)
    info = write_video(tracks, tmp_path / "m.mp4", cfg)
    frames, _, _ = _decode(tmp_path / "m.mp4")
    assert len(frames) == info.frames == sum(3 * t.steps + 2 for t in tracks)


# ----------------------------------------------------------------------------- continuous trail and contacts

BUMP = """
.....
..#..
..S..
.....
..G..
"""


class _North:
    """Always N: from S straight into the obstacle above it."""

    name = "north"

    def reset(self, worlds, diagonal, first_index=0):
        pass

    def act(self, obs, episodes):
        return np.zeros(len(episodes), dtype=np.int64)


@pytest.fixture(scope="module")
def bump(tmp_path_factory):
    cfg = EvalConfig(backend="physics", diagonal="no-corner-cut")
    (track,) = build_tracks(run_episodes(_North(), [GridWorld.from_ascii(BUMP)], cfg), cfg)
    path = tmp_path_factory.mktemp("bump") / "bump.rrd"
    record_episodes([track], path)
    return track, path


def test_rrd_trail_is_the_outcomes_trajectories(rrd, tracks):
    e, _ = _read_rrd(rrd)
    for i, t in enumerate(tracks):
        if t.backend != "physics":
            continue
        ep = t.episode
        # independently of viz.scene: the start, then every step's trajectory after its first point
        expected = np.vstack([np.asarray(ep.trajectory[0])[:1]] + [np.asarray(tr)[1:] for tr in ep.trajectory])
        rows = _rows(e[f"/episodes/{i}/agent/trail"], "LineStrips3D:strips", "step")
        last = trail_up_to(rows, t.steps)
        assert last.shape == (len(expected), 3)
        np.testing.assert_allclose(last[:, :2], expected, atol=1e-5)
        assert len(expected) > 3 * t.states  # many points per move, not the cell centres
        np.testing.assert_allclose(trail_up_to(rows, 1)[:, :2], np.asarray(ep.trajectory[0]), atol=1e-5)


def trail_up_to(rows, t: int) -> np.ndarray:
    """(P, 3) the trail a view with the recording's history range shows at step ``t``: every
    stretch logged on steps 0..t, in step order, each after the first without the point it
    shares with the one before."""
    got = sorted((s, k, v) for k, (s, v) in enumerate(rows) if s <= t)
    assert [s for s, _, _ in got] == list(range(t + 1))  # one stretch per state
    strips = [np.array(v[0], dtype=np.float64) for _, _, v in got]
    for a, b in zip(strips, strips[1:]):
        np.testing.assert_array_equal(a[-1], b[0])  # each stretch starts where the last one ended
    return np.vstack([strips[0][:1]] + [p[1:] for p in strips[1:]])


def test_rrd_contacts_of_an_episode_that_collides(bump):
    track, path = bump
    ep = track.episode
    assert ep.outcome == "collision" and ep.statuses == ["collision"]
    (contacts,) = ep.contacts
    assert len(contacts) >= 1
    e, _ = _read_rrd(path)
    rows = _rows(e["/episodes/0/agent/contacts"], "Points3D:positions", "step")
    labels = dict(_rows(e["/episodes/0/agent/contacts"], "Points3D:labels", "step"))
    (step, pts), = [r for r in rows if r[0] == max(s for s, _ in rows)]
    assert step == 1  # shown from the state after the move that collided
    pts = np.array(pts, dtype=np.float64)
    np.testing.assert_allclose(pts[:, :2], [c.point for c in contacts], atol=1e-5)
    # the point lies on the obstacle's bottom face (y = 3) above the agent's cell (2, 2)
    assert pts[0, 1] == pytest.approx(3.0, abs=0.05) and 2.0 <= pts[0, 0] <= 3.0
    assert labels[1][0] == f"impulse {contacts[0].impulse:.3f}" and contacts[0].impulse > 0
    # an episode that touches nothing logs no contacts
    e2, _ = _read_rrd(_expert_rrd(path.parent))
    assert not any(k.endswith("agent/contacts") for k in e2)


def _expert_rrd(folder):
    cfg = EvalConfig(backend="physics", diagonal="no-corner-cut")
    (track,) = build_tracks(run_episodes(ExpertPolicy(), [GridWorld.from_ascii(BUMP)], cfg), cfg)
    assert len(track.contacts) == 0
    out = folder / "expert.rrd"
    record_episodes([track], out)
    return out


def test_video_draws_the_contact_point(bump):
    track, _ = bump
    cfg = VideoConfig(view="topdown", width=320, height=320, hold_frames=0, frames_per_step=1)
    td = topdown_for(track, cfg)
    ox, oy = view_origin(cfg, "topdown")
    # beside the point (0.13 east, 0.07 south, on the floor): inside the contact's disc, clear of the N ray and its hit
    u, v = td.project(track.contacts[:1] + [[0.13, -0.07]])[0]
    at = (int(round(v)) + oy, int(round(u)) + ox)
    before, after = render_frame(track, 0, cfg), render_frame(track, 1, cfg)
    assert _rgb_close(after[at], COLORS["contact"], 0)
    assert _rgb_close(before[at], COLORS["floor"], 0)


def test_video_trail_follows_the_trajectory(tracks):
    t = next(t for t in tracks if t.backend == "physics" and t.steps > 2)
    assert len(t.trail) == t.trail_end[-1] + 1 and t.trail_end[0] == 0
    for s in range(1, t.states):  # each state is reached at the end of its move's trajectory
        np.testing.assert_allclose(t.trail[t.trail_end[s]], np.asarray(t.episode.trajectory[s - 1])[-1])
