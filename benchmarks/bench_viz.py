"""Timing of recordings and videos (prints figures; not a test).

    .venv/bin/python benchmarks/bench_viz.py [EPISODES] [VIDEO_EPISODES]

1. Recording EPISODES (default 100) expert episodes to one .rrd, grid and physics backend:
   preparing the tracks (both ray sets, the expert's path) plus logging and writing the file.
   The rollouts themselves are timed apart. Target: <= 10 s for 100 episodes.
2. Video at 640x480 (3D, top-down, both side by side): frames rendered, and rendered + encoded
   (libx264, one encoder thread, the default preset), as frames per second. Target: >= 200/s
   on one core.

Everything runs in this one process on one core (numba kernels and the encoder are single
threaded). Figures are wall-clock; CPU seconds of this process are printed beside them, which
is the fairer figure on a machine shared with other work.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gridnav import WorldConfig  # noqa: E402
from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes  # noqa: E402
from viz.record import record_episodes  # noqa: E402
from viz.scene import build_tracks  # noqa: E402
from viz.video import VideoConfig, frame_count, render_frames, write_video  # noqa: E402


class Clock:
    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.w, time.process_time() - self.c


def bench_record(n: int, out: Path) -> None:
    worlds = eval_worlds(WorldConfig(wall_count=3), n, seed=0)
    print(f"recording {n} expert episodes (20x20, 3 walls) to one .rrd, target <= 10 s")
    for backend in ("grid", "physics"):
        cfg = EvalConfig(backend=backend)
        with Clock() as roll:
            episodes = run_episodes(ExpertPolicy(), worlds, cfg)
        with Clock() as prep:
            tracks = build_tracks(episodes, cfg)
        path = out / f"bench_{backend}.rrd"
        with Clock() as rec:
            record_episodes(tracks, path)
        steps = sum(t.steps for t in tracks)
        total_w, total_c = prep.wall + rec.wall, prep.cpu + rec.cpu
        print(f"  {backend:8s} {n} episodes, {steps} steps: tracks {prep.wall:.2f} s + log/write {rec.wall:.2f} s "
              f"= {total_w:.2f} s wall ({total_c:.2f} s CPU); {path.stat().st_size / 1e6:.1f} MB "
              f"[rollouts apart: {roll.wall:.2f} s]")


def bench_video(n: int, out: Path) -> None:
    worlds = eval_worlds(WorldConfig(wall_count=3), n, seed=1)
    cfg = EvalConfig(backend="physics")
    tracks = build_tracks(run_episodes(ExpertPolicy(), worlds, cfg), cfg)
    print(f"video at 640x480, {n} physics episodes, target >= 200 frames/s rendered + encoded on one core")
    for view in ("3d", "topdown", "both"):
        vc = VideoConfig(view=view, width=640, height=480)
        frames = frame_count(tracks, vc)
        for _ in render_frames(tracks[:1], vc):  # compile the kernels outside the timing
            pass
        with Clock() as r:
            for _ in render_frames(tracks, vc):
                pass
        with Clock() as e:
            info = write_video(tracks, out / f"bench_{view}.mp4", vc)
        assert info.frames == frames
        print(f"  {view:8s} {frames} frames: render {frames / r.wall:6.0f}/s wall ({frames / r.cpu:6.0f}/s CPU); "
              f"render+encode {frames / e.wall:6.0f}/s wall ({frames / e.cpu:6.0f}/s CPU), "
              f"{info.path.stat().st_size / 1e3:.0f} kB ({vc.preset}, crf {vc.crf})")


def bench_presets(n: int, out: Path) -> None:
    worlds = eval_worlds(WorldConfig(wall_count=3), n, seed=1)
    cfg = EvalConfig(backend="physics")
    tracks = build_tracks(run_episodes(ExpertPolicy(), worlds, cfg), cfg)
    print("libx264 presets, 3D view at 640x480 (render + encode):")
    for preset in ("ultrafast", "superfast", "veryfast"):
        vc = VideoConfig(view="3d", width=640, height=480, preset=preset)
        with Clock() as e:
            info = write_video(tracks, out / f"preset_{preset}.mp4", vc)
        print(f"  {preset:9s} {info.frames / e.wall:6.0f}/s wall ({info.frames / e.cpu:6.0f}/s CPU), "
              f"{info.path.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="Timing of recordings and videos (prints figures; not a test).")
    p.add_argument("episodes", nargs="?", type=int, default=100, help="episodes recorded (default 100)")
    p.add_argument("video_episodes", nargs="?", type=int, default=20, help="episodes rendered to video (default 20)")
    args = p.parse_args()
    n, nv = args.episodes, args.video_episodes
    with tempfile.TemporaryDirectory() as d:
        bench_record(n, Path(d))
        bench_video(nv, Path(d))
        bench_presets(nv, Path(d))
