"""Headless video of episodes: a top-down view and a 3D perspective view, drawn with OpenCV
and numba kernels, encoded as H.264 mp4.

Frames (BGR uint8) carry a text band on top (episode, backend, step, move and its optimal
moves, both backends' readings, outcome) and below it the views, alone or side by side
(top-down left, 3D right). An episode of T steps gives ``T * frames_per_step + 1`` frames
(one per state, plus in-between frames while the agent moves) and ``hold_frames`` more of its
final state.

* **Top-down**: north up, one cell = ``scale`` pixels (:class:`viz.camera.TopDown`); single
  obstacles and walls in their colours, the expert's path, the agent's trail, the rays and
  their hit points.
* **Any H x W world** (a map file's): a frame is ``width x height`` whatever the world; the
  world is scaled to fit each view (a 300 x 200 map in the default 960 x 480 ``both`` frame:
  about 1.5 pixels a cell). Where a cell is under :data:`viz.layers.GRID_MIN_PX` pixels the
  cell lines are left out, and markers keep :data:`viz.layers.MARKER_MIN_PX`.
* **3D**: a pinhole camera (:class:`viz.camera.Camera`) looking down at the world's centre.
  The static scene (:mod:`viz.layers`: floor, grid, path, markers, unit cubes with faces shaded
  by a fixed light, drawn in depth order) is drawn once per episode together with a depth map;
  rays, trail, hit points and the sphere (resting on the floor, z = radius) are drawn per frame
  (:mod:`viz.raster`) with a depth test against it, so a cube in front hides what is behind it.
* **Encoding** (:mod:`viz.encode`): PyAV's libx264, yuv420p, ``+faststart``, constant quality
  ``crf``; without PyAV, OpenCV's ``mp4v`` writer with a logged warning. Files are written to a
  temporary name and renamed into place; nothing is left behind on failure.

This module holds what a video is (:class:`VideoConfig`, which frames an episode gives) and
writes it (:func:`write_video`); :class:`viz.render.Renderer` draws the frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from gridnav.errors import ConfigError
from gridnav.files import AtomicFile, check_out_path
from gridnav.validate import check_choice, check_int, check_number

from .camera import AZIMUTH, ELEVATION, FOV, Camera, TopDown
from .encode import VideoError, open_writer
from .layers import shade
from .render import FrameState, Renderer
from .scene import Track

__all__ = [
    "VideoConfig", "VideoInfo", "VideoError", "write_video", "render_frames", "render_frame", "frame_count",
    "frames_per_episode", "camera_for", "topdown_for", "view_origin", "Camera", "TopDown", "Renderer",
    "FrameState", "shade",
]

VIEWS = ("topdown", "3d", "both")
RAY_SETS = ("own", "grid", "physics", "both")
ENCODERS = ("auto", "pyav", "opencv")
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow",
           "placebo")
"""libx264's speed presets, fastest first."""


MIN_FPS, MAX_FPS = 1.0, 240.0
"""The frame rates a video may have: at least one frame a second (a player shows it), at most 240."""


@dataclass(frozen=True)
class VideoConfig:
    """What a video shows and how it is encoded. Validated on construction."""

    view: str = "both"
    """``topdown``, ``3d`` or ``both`` (side by side: top-down left, 3D right)."""
    width: int = 960
    """Frame width, pixels (even)."""
    height: int = 480
    """Frame height, pixels (even), text band included."""
    fps: float = 10.0
    """Frames per second of the file, in [MIN_FPS, MAX_FPS]."""
    frames_per_step: int = 1
    """Frames per move: 1 shows each state once; more adds in-between frames of the motion."""
    hold_frames: int = 5
    """Extra frames of each episode's final state."""
    rays: str = "own"
    """Which rays to draw: ``own`` (the backend the episode ran on), ``grid``, ``physics`` or
    ``both`` (the grid's wide, the physics' as a thin dark core over them). Rays are coloured by
    reading (red 0 .. green 8+); where the backends disagree they are drawn wider in cyan."""
    crf: int = 23
    """libx264 constant-quality factor (0 lossless .. 51 worst)."""
    preset: str = "ultrafast"
    """libx264 speed preset. ``ultrafast`` (about 2 ms a 640x480 frame on one core) keeps
    rendering + encoding above 200 frames/s; ``superfast`` / ``veryfast`` give files about half
    / a third the size at 1.5x / 2x the encoding time."""
    threads: int = 1
    """Encoder threads (0: libx264 decides)."""
    encoder: str = "auto"
    """``auto`` (PyAV, else OpenCV with a warning), ``pyav`` or ``opencv``."""
    azimuth: float = AZIMUTH
    """3D camera direction seen from the world's centre, degrees counter-clockwise from east
    (-90: the camera stands south of the world and looks north)."""
    elevation: float = ELEVATION
    """3D camera height angle above the floor, degrees."""
    fov: float = FOV
    """3D camera vertical field of view, degrees."""

    def __post_init__(self):
        check_choice("view", self.view, VIEWS)
        check_choice("rays", self.rays, RAY_SETS)
        check_choice("encoder", self.encoder, ENCODERS)
        check_choice("preset", self.preset, PRESETS)
        values = {}
        for name in ("width", "height"):
            v = values[name] = check_int(name, getattr(self, name), 64, 8192)
            if v % 2:
                raise ConfigError(name, v, "an even integer in [64, 8192]")
        values["fps"] = check_number("fps", self.fps, MIN_FPS, MAX_FPS)
        for name, lo, hi in (("frames_per_step", 1, 120), ("hold_frames", 0, 10000), ("crf", 0, 51),
                             ("threads", 0, 64)):
            values[name] = check_int(name, getattr(self, name), lo, hi)
        values["azimuth"] = check_number("azimuth", self.azimuth)
        values["elevation"] = check_number("elevation", self.elevation, 5.0, 90.0)
        values["fov"] = check_number("fov", self.fov, 10.0, 120.0)
        for name, v in values.items():
            object.__setattr__(self, name, v)

    @property
    def band(self) -> int:
        """Height of the text band, pixels."""
        return max(36, min(60, int(round(self.height * 0.12))))

    def view_sizes(self) -> list[tuple[str, int, int]]:
        """(view, width, height) of each view, left to right."""
        h = self.height - self.band
        if self.view == "both":
            half = self.width // 2
            return [("topdown", half, h), ("3d", self.width - half, h)]
        return [(self.view, self.width, h)]


# ----------------------------------------------------------------------------- frames

def frames_per_episode(steps: int, config: VideoConfig) -> int:
    """Frames an episode of ``steps`` moves gives."""
    return steps * config.frames_per_step + 1 + config.hold_frames


def frame_count(tracks: Sequence[Track], config: VideoConfig) -> int:
    """Frames the video of ``tracks`` has."""
    return sum(frames_per_episode(t.steps, config) for t in tracks)


def _schedule(track: Track, index: int, total: int, config: VideoConfig) -> Iterator[FrameState]:
    k = config.frames_per_step
    for s in range(track.steps + 1):
        yield FrameState(track, index, total, s, track.positions[s], s == track.steps)
        if s < track.steps:
            for j in range(1, k):
                yield FrameState(track, index, total, s, track.position_at(s, j / k), False)
    for _ in range(config.hold_frames):
        yield FrameState(track, index, total, track.steps, track.positions[-1], True)


def _frames(tracks: Sequence[Track], config: VideoConfig) -> Iterator[np.ndarray]:
    """Frames in one reused buffer (each is overwritten by the next)."""
    renderer = Renderer(config)
    for i, track in enumerate(tracks):
        for state in _schedule(track, i, len(tracks), config):
            yield renderer.render(state)


def render_frames(tracks: Sequence[Track], config: VideoConfig = VideoConfig()) -> Iterator[np.ndarray]:
    """The video's frames (BGR uint8, ``config.height x config.width``), episode after episode."""
    for frame in _frames(tracks, config):
        yield frame.copy()


def render_frame(track: Track, step: int, config: VideoConfig = VideoConfig(), index: int = 0, total: int = 1,
                 final: bool | None = None) -> np.ndarray:
    """One frame of ``track`` at state ``step`` (a picture for docs and tests)."""
    return Renderer(config).render(FrameState.at(track, step, index, total, final)).copy()


def _view_size(config: VideoConfig, view: str) -> tuple[int, int]:
    sizes = {v: (w, h) for v, w, h in config.view_sizes()}
    return sizes.get(view, (config.width, config.height - config.band))


def camera_for(track: Track, config: VideoConfig = VideoConfig()) -> Camera:
    """The 3D view's camera for ``track`` under ``config``."""
    H, W = track.episode.world.occupancy.shape
    w, h = _view_size(config, "3d")
    return Camera.fit(W, H, w, h, config.azimuth, config.elevation, config.fov)


def topdown_for(track: Track, config: VideoConfig = VideoConfig()) -> TopDown:
    """The top-down view's mapping for ``track`` under ``config``."""
    H, W = track.episode.world.occupancy.shape
    w, h = _view_size(config, "topdown")
    return TopDown.fit(W, H, w, h)


def view_origin(config: VideoConfig, view: str) -> tuple[int, int]:
    """(x, y) pixel offset of ``view``'s top-left corner in the frame."""
    x = 0
    for v, w, _ in config.view_sizes():
        if v == view:
            return x, config.band
        x += w
    raise ConfigError("view", view, "a view present in config.view")


# ----------------------------------------------------------------------------- the file

@dataclass(frozen=True)
class VideoInfo:
    """What :func:`write_video` wrote."""

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    codec: str
    """``h264`` (PyAV) or ``mpeg4`` (the OpenCV fallback)."""


def write_video(tracks: Sequence[Track], path, config: VideoConfig = VideoConfig(),
                progress: Callable[[int, int], None] | None = None) -> VideoInfo:
    """Render ``tracks`` (see :func:`viz.scene.build_track`) to an mp4 at ``path``, atomically.
    ``progress(done, total)`` is called with frame counts."""
    path = check_out_path(path, ".mp4")
    if not tracks:
        raise ConfigError("tracks", len(tracks), "at least one episode")
    total = frame_count(tracks, config)
    n = 0
    with AtomicFile(path, ".mp4") as tmp:
        writer = open_writer(tmp, config)
        codec = writer.codec
        try:
            for frame in _frames(tracks, config):
                writer.write(frame)
                n += 1
                if progress is not None and (n % 25 == 0 or n == total):
                    progress(n, total)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    return VideoInfo(path, n, config.width, config.height, float(config.fps), codec)
