"""Writing frames to an mp4: PyAV's libx264 (H.264, yuv420p, ``+faststart`` so the moov atom
comes first and players can start before the download ends, constant quality ``crf``), or,
without PyAV, OpenCV's ``mp4v`` writer (MPEG-4 Part 2, which browsers do not play) with a
logged warning. Frames are BGR uint8 of the configuration's even width and height (yuv420p
halves the chroma planes)."""

from __future__ import annotations

import logging
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gridnav.errors import GridnavError

if TYPE_CHECKING:
    from .video import VideoConfig

log = logging.getLogger(__name__)


class VideoError(GridnavError):
    """The video could not be encoded."""


class _PyAVWriter:
    """H.264 through PyAV's libx264."""

    codec = "h264"

    def __init__(self, path: Path, config: VideoConfig):
        import av

        self.container = av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"})
        rate = Fraction(config.fps).limit_denominator(1001)
        self.stream = self.container.add_stream("libx264", rate=rate)
        self.stream.width = config.width
        self.stream.height = config.height
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.thread_count = config.threads
        self.stream.options = {"crf": str(config.crf), "preset": config.preset}
        self.n = 0
        w, h = config.width, config.height
        self.yuv = np.empty((h * 3 // 2, w), np.uint8)
        self.frame = av.VideoFrame(w, h, "yuv420p")
        planes = self.frame.planes
        # libx264 copies each picture in ``encode``, so one frame can be refilled every time
        self.reuse = (planes[0].line_size == w and planes[1].line_size == w // 2 and planes[2].line_size == w // 2)
        self.parts = (self.yuv[:h], self.yuv[h:h + h // 4], self.yuv[h + h // 4:])

    def write(self, frame_bgr: np.ndarray) -> None:
        import av
        import cv2

        cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2YUV_I420, dst=self.yuv)
        if self.reuse:
            f = self.frame
            for plane, part in zip(f.planes, self.parts):
                plane.update(part)
        else:
            f = av.VideoFrame.from_ndarray(self.yuv, format="yuv420p")
        f.pts = self.n
        self.n += 1
        for pkt in self.stream.encode(f):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode(None):
            self.container.mux(pkt)
        self.container.close()

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # the file is removed anyway
            pass


class _OpenCVWriter:
    """MPEG-4 Part 2 through OpenCV's mp4v writer (the fallback)."""

    codec = "mpeg4"

    def __init__(self, path: Path, config: VideoConfig):
        import cv2

        self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(config.fps),
                                      (config.width, config.height))
        if not self.writer.isOpened():
            raise VideoError(f"out: OpenCV could not open an mp4v writer for {str(path)!r}")

    def write(self, frame_bgr: np.ndarray) -> None:
        self.writer.write(frame_bgr)

    def close(self) -> None:
        self.writer.release()

    def abort(self) -> None:
        self.writer.release()


def open_writer(path: Path, config: VideoConfig):
    """A writer (``write(frame)``, ``close()``, ``abort()``, ``codec``) for ``config.encoder``."""
    if config.encoder in ("auto", "pyav"):
        try:
            import av  # noqa: F401
        except ImportError:
            if config.encoder == "pyav":
                raise VideoError("encoder: PyAV is not installed (pip install av)") from None
            log.warning("PyAV is not installed (pip install av): writing MPEG-4 Part 2 with OpenCV's mp4v "
                        "writer; browsers will not play it")
            return _OpenCVWriter(path, config)
        return _PyAVWriter(path, config)
    return _OpenCVWriter(path, config)
