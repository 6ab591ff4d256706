"""Record a few expert episodes, on the grid and in physics, to a Rerun .rrd and an mp4.

    .venv/bin/python examples/record_and_video.py [OUT_DIR] [EPISODES]

Headless and quick (seconds). GRIDNAV_EXAMPLE_WIDTH / GRIDNAV_EXAMPLE_HEIGHT set the frame
size (default 960 x 480); open the recording with ``rerun OUT_DIR/episodes.rrd``.
"""

import argparse
import os
from pathlib import Path

from gridnav import WorldConfig
from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes
from viz.record import record_episodes
from viz.scene import build_tracks
from viz.video import VideoConfig, write_video

p = argparse.ArgumentParser(description="Expert episodes on the grid and in physics to a Rerun .rrd and an mp4.")
p.add_argument("out", nargs="?", type=Path, default=Path("runs/example"), help="output folder (default runs/example)")
p.add_argument("episodes", nargs="?", type=int, default=2, help="episodes (default 2)")
args = p.parse_args()
out, n = args.out, args.episodes
width = int(os.environ.get("GRIDNAV_EXAMPLE_WIDTH", 960))
height = int(os.environ.get("GRIDNAV_EXAMPLE_HEIGHT", 480))

# The same worlds driven by the expert on both backends; each track carries both ray sets.
worlds = eval_worlds(WorldConfig(wall_count=2), n, seed=7)
tracks = []
for backend in ("grid", "physics"):
    config = EvalConfig(backend=backend)
    episodes = run_episodes(ExpertPolicy(), worlds, config)
    tracks += build_tracks(episodes, config)
    print(f"{backend:8s}", ", ".join(f"{e.outcome} in {e.steps} steps" for e in episodes))

files = record_episodes(tracks, out / "episodes.rrd")
print(f"recording -> {files[0]}  (episodes/0..{len(tracks) - 1}; open with: rerun {files[0]})")
info = write_video(tracks, out / "episodes.mp4", VideoConfig(view="both", width=width, height=height, rays="both"))
print(f"video     -> {info.path}  ({info.frames} frames {info.width}x{info.height}, {info.codec})")
