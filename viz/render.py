"""The renderer: draws the frames of one video configuration, a top-down view and a 3D view of
a world, the agent and its rays, into one reused buffer.

    renderer = Renderer(config)                                 # a viz.video.VideoConfig
    frame = renderer.render(FrameState.at(track, s))            # the whole frame, band included
    view = renderer.render_view(FrameState.at(track, s), "3d")  # one view, no band

Both return views into the renderer's buffer, overwritten by the next call (copy to keep).
Each episode's static layers (:mod:`viz.layers`) and projections are computed once, when the
renderer first sees its track; per frame the static layer is copied in and the trail, the rays
of the shown state, their hit points and the agent are drawn over it (:mod:`viz.raster`),
depth tested in the 3D view so a cube in front hides what is behind it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gridnav.errors import ConfigError

from .band import band
from .camera import Camera, TopDown
from .layers import MARKER_MIN_PX, Layer3D, static_3d, static_topdown
from .raster import disc, discs, lines, shadow, sphere
from .scene import COLORS, RaySet, Track, bgr, reading_colors

if TYPE_CHECKING:
    from .video import VideoConfig


@dataclass
class FrameState:
    """What one frame shows."""

    track: Track
    index: int
    """The episode's index in the video (for the band: ``episode index + 1 / total``)."""
    total: int
    """Episodes in the video."""
    step: int
    """The state whose rays and readings are shown."""
    position: np.ndarray
    """The agent's centre in this frame, world units."""
    final: bool
    """Whether the band shows the outcome (the episode's last state)."""

    @classmethod
    def at(cls, track: Track, step: int, index: int = 0, total: int = 1, final: bool | None = None) -> "FrameState":
        """The agent resting at state ``step`` (``final`` None: whether it is the last state)."""
        return cls(track, index, total, step, track.positions[step], step >= track.steps if final is None else final)


def ray_sets(track: Track, which: str) -> list[RaySet]:
    """The RaySets to draw for ``which`` (see ``VideoConfig.rays``), grid first."""
    own = track.own_rays()
    if which == "own":
        return [own]
    if which == "grid":
        return [track.grid]
    if which == "physics":
        return [track.physics] if track.physics is not None else [track.grid]
    return [r for r in (track.grid, track.physics) if r is not None]


@dataclass
class _RayDraw:
    """One ray set of one track, projected for one view: per state s, 8 segments."""

    seg: np.ndarray
    """(S, 8, 6) u0 v0 z0 u1 v1 z1."""
    col: np.ndarray
    """(S, 8, 3) BGR float."""
    hw: np.ndarray
    """(S, 8) half-widths, px."""


def _ray_colors(track: Track, rays) -> tuple[np.ndarray, np.ndarray]:
    col = reading_colors(rays.readings)[..., ::-1].astype(np.float64)
    col[track.disagree] = bgr(COLORS["disagree"])
    return col, np.where(track.disagree, 1.8, 1.0)


class Renderer:
    """Draws the frames of one configuration (a :class:`viz.video.VideoConfig`) into one reused
    buffer of ``config.height x config.width`` BGR pixels; keeps the static layers and
    projections of the episode it drew last."""

    def __init__(self, config: VideoConfig):
        self.config = config
        self.sizes = config.view_sizes()
        self.frame = np.empty((config.height, config.width, 3), np.uint8)
        self._track = None
        self._views: list = []
        self._band_key = None
        self._flat_zb: dict = {}

    def _prepare(self, track: Track):
        if self._track is track:
            return
        cfg = self.config
        H, W = track.episode.world.occupancy.shape
        self._views = []
        x0 = 0
        both = len(ray_sets(track, cfg.rays)) > 1
        for view, w, h in self.sizes:
            out = self.frame[cfg.band:, x0:x0 + w]
            x0 += w
            rays = []
            if view == "topdown":
                td = TopDown.fit(W, H, w, h)
                static = static_topdown(track, td, w, h)
                if (h, w) not in self._flat_zb:
                    self._flat_zb[(h, w)] = np.full((h, w), np.float32(3e38))
                zb = self._flat_zb[(h, w)]
                hw = max(0.8, td.scale / 18.0)
                for rs in ray_sets(track, cfg.rays):
                    o = td.project(rs.origins)
                    e = td.project(rs.ends.reshape(-1, 2)).reshape(-1, 8, 2)
                    seg = np.concatenate([np.broadcast_to(o[:, None, :], e.shape), np.ones(e.shape[:2] + (1,)),
                                          e, np.ones(e.shape[:2] + (1,))], axis=2)
                    col, wf = _ray_colors(track, rs)
                    if both and rs is track.physics:  # drawn over the grid rays: a thin dark core
                        col, wf = col * 0.5, np.full_like(wf, 0.45)
                    rays.append(_RayDraw(np.ascontiguousarray(seg), col, hw * wf))
                trail = np.column_stack([td.project(track.trail), np.ones(len(track.trail))])
                contacts = np.column_stack([td.project(track.contacts), np.ones(len(track.contacts))])
                self._views.append(dict(view=view, out=out, static=static, zb=zb, td=td, rays=rays, trail=trail,
                                        contacts=contacts, contact_r=max(2.0, 0.18 * td.scale), hw=hw, px=td.scale))
            else:
                cam = Camera.fit(W, H, w, h, cfg.azimuth, cfg.elevation, cfg.fov)
                layer = static_3d(track, cam)
                r = track.radius
                centre_uv, centre_z = cam.project(np.column_stack([track.positions, np.full(track.states, r)]))
                hw = max(0.9, cam.focal * 0.035 / float(np.median(centre_z)))
                for rs in ray_sets(track, cfg.rays):
                    ouv, oz = cam.project(np.column_stack([rs.origins, np.full(len(rs.origins), r)]))
                    pts = rs.ends.reshape(-1, 2)
                    euv, ez = cam.project(np.column_stack([pts, np.full(len(pts), r)]))
                    S = len(rs.origins)
                    seg = np.concatenate([np.broadcast_to(ouv[:, None, :], (S, 8, 2)),
                                          np.broadcast_to(oz[:, None, None], (S, 8, 1)),
                                          euv.reshape(S, 8, 2), ez.reshape(S, 8, 1)], axis=2)
                    col, wf = _ray_colors(track, rs)
                    if both and rs is track.physics:  # drawn over the grid rays: a thin dark core
                        col, wf = col * 0.5, np.full_like(wf, 0.45)
                    rays.append(_RayDraw(np.ascontiguousarray(seg), col, hw * wf))
                tuv, tz = cam.project(np.column_stack([track.trail, np.full(len(track.trail), 0.01)]))
                cuv, cz = cam.project(np.column_stack([track.contacts, np.full(len(track.contacts), 0.1)]))
                self._views.append(dict(view=view, out=out, static=layer.image, zb=layer.depth, layer=layer, cam=cam,
                                        eye=np.asarray(cam.eye, dtype=np.float64),
                                        rays=rays, trail=np.column_stack([tuv, tz]),
                                        contacts=np.column_stack([cuv, cz]), contact_r=max(2.0, 3.5 * hw), hw=hw))
        self._track = track

    def render(self, state: FrameState) -> np.ndarray:
        """The frame for ``state``, in the renderer's buffer (overwritten by the next call)."""
        cfg = self.config
        self._prepare(state.track)
        band_key = (id(state.track), state.index, state.step, state.final)
        if band_key != self._band_key:
            self.frame[: cfg.band] = band(state, cfg.width, cfg.band)
            self._band_key = band_key
        for v in self._views:
            self._draw(v, state)
        return self.frame

    def render_view(self, state: FrameState, view: str) -> np.ndarray:
        """The ``view`` (``topdown`` or ``3d``, one of :attr:`views`) of the frame for ``state``,
        without the text band: an (h, w, 3) BGR view into the renderer's buffer."""
        self._prepare(state.track)
        for v in self._views:
            if v["view"] == view:
                self._draw(v, state)
                return v["out"]
        raise ConfigError("view", view, "one of " + ", ".join(self.views))

    @property
    def views(self) -> tuple[str, ...]:
        """The views of a frame, left to right."""
        return tuple(v for v, _, _ in self.sizes)

    def _draw(self, v, state: FrameState) -> None:
        np.copyto(v["out"], v["static"])
        if v["view"] == "topdown":
            self._draw_topdown(v, state)
        else:
            self._draw_3d(v, state)

    @staticmethod
    def _dynamic(v, state, trail_now, bias, hit_dz):
        """The continuous trail up to state ``state.step`` then ``trail_now`` (u, v, z), the rays of
        the shown state and their hits, and the contacts of the moves before it (red discs)."""
        s = state.step
        t = state.track
        trail = np.vstack([v["trail"][: int(t.trail_end[min(s, t.steps)]) + 1], trail_now[None]])
        tc = bgr(COLORS["trail"])
        n = len(trail) - 1
        seg = [np.column_stack([trail[:-1], trail[1:]])]
        col = [np.tile(np.array(tc, float), (n, 1))]
        hw = [np.full(n, v["hw"])]
        for rd in v["rays"]:
            seg.append(rd.seg[s])
            col.append(rd.col[s])
            hw.append(rd.hw[s])
        seg, col, hw = np.concatenate(seg), np.concatenate(col), np.concatenate(hw)
        lines(v["out"], v["zb"], seg, col, hw, bias)
        hits = seg[n:, 3:6].copy()
        hits[:, 2] -= hit_dz
        discs(v["out"], v["zb"], hits, col[n:], np.maximum(2.0, hw[n:] * 2.4), bias)
        seen = t.contact_step < s
        if seen.any():
            pts = v["contacts"][seen]
            cc = np.tile(np.array(bgr(COLORS["contact"]), float), (len(pts), 1))
            discs(v["out"], v["zb"], pts, cc, np.full(len(pts), v["contact_r"]), bias)

    def _draw_topdown(self, v, state: FrameState) -> None:
        td = v["td"]
        t = state.track
        c = td.project(state.position[None])[0]
        self._dynamic(v, state, np.array([c[0], c[1], 1.0]), 1.0, 0.0)
        ac = [float(k) for k in bgr(COLORS["agent"])]
        rad = max(t.radius * td.scale, MARKER_MIN_PX)
        disc(v["out"], v["zb"], c[0], c[1], 1.0, rad, 40.0, 40.0, 40.0, 1.0)
        disc(v["out"], v["zb"], c[0], c[1], 1.0, rad - 1.2, ac[0], ac[1], ac[2], 1.0)

    def _draw_3d(self, v, state: FrameState) -> None:
        layer: Layer3D = v["layer"]
        cam = v["cam"]
        t = state.track
        r = t.radius
        px, py = float(state.position[0]), float(state.position[1])
        cuv, cz = cam.project([[px, py, r], [px, py, 0.01]])
        rpx = max(cam.focal * r / cz[0], MARKER_MIN_PX)
        img = v["out"]
        shadow(img, layer.rays, v["eye"], layer.floor_visible, px, py, r * 1.05, 0.45,
               cuv[1, 0], cuv[1, 1], rpx * 1.4)
        self._dynamic(v, state, np.array([cuv[1, 0], cuv[1, 1], cz[1]]), 2e-3, 0.02)
        ac = [float(k) for k in bgr(COLORS["agent"])]
        lc = layer.light_cam
        sphere(img, v["zb"], cuv[0, 0], cuv[0, 1], cz[0], rpx, r, ac[0], ac[1], ac[2], lc[0], lc[1], lc[2], 0.35, 0.75)
