"""A picture of what a recording holds, without the Rerun viewer (which needs a display).

:func:`recording_frame` reads one episode back from an .rrd with Rerun's own reader
(``rerun.chunk.RrdReader``): the obstacles and their classes, an inflated map's added cells,
start, goal, the expert's path, the agent's position and both ray sets at one step. It rebuilds the scene from those values
alone and draws it with the video's 3D renderer, so the picture shows the recording's contents,
not the episode the recording was made from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridnav.errors import GridnavError
from gridnav.world import GridWorld

from .scene import COLORS, RaySet, Track
from .render import FrameState, Renderer
from .video import VideoConfig


@dataclass
class _Recorded:
    world: GridWorld
    outcome: str = ""


def _entities(path, prefix: str) -> dict:
    from rerun.chunk import RrdReader

    out: dict = {}
    for c in RrdReader(path).stream():
        if c.entity_path.startswith(prefix + "/"):
            out.setdefault(c.entity_path[len(prefix) + 1:], []).append(c.to_record_batch())
    if not out:
        raise GridnavError(f"recording: no entities under {prefix or '/'!r} in {str(path)!r}")
    return out


def _static(chunks, component):
    for b in chunks:
        if component in b.schema.names and "step" not in b.schema.names and "sim_time" not in b.schema.names:
            return b.column(component).to_pylist()[0]
    raise GridnavError(f"recording: no static {component}")


def _by_step(chunks, component) -> dict:
    out = {}
    for b in chunks:
        if component in b.schema.names and "step" in b.schema.names:
            for s, v in zip(b.column("step").to_pylist(), b.column(component).to_pylist()):
                out[s] = v
    return out


def recorded_track(path, episode: int | None = 0) -> Track:
    """The Track an episode's recording describes (``episode`` None: a ``files``-layout file
    whose entities sit at the root)."""
    prefix = "" if episode is None else f"/episodes/{episode}"
    e = _entities(Path(path), prefix)
    half = np.array(_static(e["world/floor"], "Boxes3D:half_sizes")[0])
    W, H = int(round(2 * half[0])), int(round(2 * half[1]))
    centres = np.array(_static(e["world/obstacles"], "Boxes3D:centers"), dtype=np.float64).reshape(-1, 3)
    classes = np.array(_static(e["world/obstacles"], "Boxes3D:class_ids"))
    cells = np.floor(centres[:, :2]).astype(np.int64)
    occ = np.zeros((H, W), dtype=bool)
    occ[cells[:, 1], cells[:, 0]] = True
    start = tuple(int(v) for v in np.floor(_static(e["world/start"], "Points3D:positions")[0][:2]))
    goal = tuple(int(v) for v in np.floor(_static(e["world/goal"], "Points3D:positions")[0][:2]))
    path_pts = np.array(_static(e["expert/path"], "LineStrips3D:strips")[0])
    radius = float(_static(e["agent/body"], "Ellipsoids3D:half_sizes")[0][0])
    body = _by_step(e["agent/body"], "Ellipsoids3D:centers")
    steps = sorted(body)
    positions = np.array([body[s][0][:2] for s in steps], dtype=np.float64)
    sets, colours = {}, {}
    for backend in ("grid", "physics"):
        if f"agent/rays/{backend}" not in e:
            continue
        strips = _by_step(e[f"agent/rays/{backend}"], "LineStrips3D:strips")
        cols = _by_step(e[f"agent/rays/{backend}"], "LineStrips3D:colors")
        readings = _by_step(e[f"sensors/{backend}"], "Scalars:scalars")
        seg = np.array([strips[s] for s in steps], dtype=np.float64)  # (S, 8, 2, 3)
        sets[backend] = RaySet(seg[:, 0, 0, :2], np.array([readings[s] for s in steps]), seg[:, :, 1, :2])
        colours[backend] = np.array([cols[s] for s in steps], dtype=np.uint32)
    cyan = int.from_bytes(bytes([*COLORS["disagree"], 255]), "big")
    disagree = next(iter(colours.values())) == cyan
    world = GridWorld(occ, start, goal)
    inflated = None
    if "world/inflated" in e:  # an inflated map's added cells
        tiles = np.array(_static(e["world/inflated"], "Boxes3D:centers"), dtype=np.float64).reshape(-1, 3)
        inflated = np.floor(tiles[:, :2]).astype(np.int64)
    return Track(_Recorded(world), "physics" if "physics" in sets else "grid", radius, positions,
                 np.floor(positions).astype(np.int64), np.zeros(len(steps)), np.zeros((0, 2)), np.zeros(0),
                 np.zeros(0, np.int64), sets.get("grid"), sets.get("physics"), disagree,
                 np.floor(path_pts[:, :2]).astype(np.int64), cells, classes == 2, inflated=inflated)


def recording_frame(path, episode: int | None = 0, step: int = 0, width: int = 640, height: int = 480,
                    rays: str = "both", caption: str | None = None) -> np.ndarray:
    """The 3D view (BGR, ``height x width``) of an episode's recording at ``step``, drawn from
    the values read back out of the .rrd; ``caption`` is written in its top-left corner."""
    track = recorded_track(path, episode)
    step = min(step, track.states - 1)
    total = next(h for h in range(height + 2, height + 200, 2) if h - VideoConfig(height=h).band == height)
    config = VideoConfig(view="3d", width=width, height=total, rays=rays)
    img = Renderer(config).render_view(FrameState.at(track, step, final=False), "3d").copy()
    if caption:
        import cv2

        (tw, th), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        img[: th + 12, : tw + 14] = (img[: th + 12, : tw + 14] * 0.25 + 25).astype(np.uint8)
        cv2.putText(img, caption, (7, th + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
    return img
