"""Rerun recordings (.rrd) of episodes: the world, the agent, both backends' rays, the sensor
series and a text log, with a default blueprint.

Entity tree of one episode (under ``episodes/{i}/`` when several share a file, at the root
when each has its own file); world frame RIGHT_HAND_Z_UP, one cell = one unit::

    world/floor          Boxes3D, static: the floor slab (top at z = 0)
    world/grid           LineStrips3D, static: the cell lines
    world/edge           Boxes3D, static: a low fence along the world's edge
    world/obstacles      Boxes3D, static: one unit cube per blocked cell (x, y) centred at
                         (x + .5, y + .5, .5); single obstacles and wall cells (class 1 / 2)
                         in their own colours
    world/inflated       Boxes3D, static, on an inflated map only (gridnav.inflation.InflatedWorld):
                         a flat translucent tile on each cell the inflation blocks for the
                         agent's centre that the raw map has free; world/obstacles then holds
                         the raw map's cells
    world/start          Points3D, static
    world/goal           Points3D, static
    expert/path          LineStrips3D, static: the expert's A* path
    agent/body           Ellipsoids3D: a sphere resting on the floor (centre z = radius);
                         one position per state on ``step`` and ``sim_time``, plus the
                         physics sub-steps (or the grid's glide) on ``sim_time`` only
    agent/trail          LineStrips3D: per state, the stretch of the continuous path its
                         move added (physics: the outcomes' trajectories, one point per
                         control period; see viz.scene), so the data grow linearly with the
                         moves; the blueprint's 3D view shows every stretch up to the time
                         cursor (see :data:`HISTORY`): the path so far
    agent/contacts       Points3D: one row per contact, where the agent touched an obstacle or
                         an edge, labelled ``impulse <mass * cells / s>`` (physics only); shown
                         up to the time cursor as the trail is
    agent/rays/grid      LineStrips3D: 8 rays per state, coloured by reading (cyan where the
                         backends disagree)
    agent/rays/grid/hits Points3D: their 8 end points
    agent/rays/physics   (and /hits) the same for the physics sensors
    sensors/grid         Scalars: 8 values per state, one series per sensor (named
                         "grid N" .. "grid NW", one colour per direction)
    sensors/physics      the same for the physics readings
    sensors/disagreements Scalars: how many rays disagree
    log                  TextLog: each step's move, its optimal moves and what happened;
                         the outcome at the last state

Timelines: ``step`` (sequence: state s = the start, then after each move) and ``sim_time``
(duration, seconds since the episode's start; see :mod:`viz.scene` for the grid's nominal
clock). Files are written to a temporary name and renamed into place; nothing is left on
failure. Library code never prints: progress goes to an optional callback.
"""

from __future__ import annotations

import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import chain, islice
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from gridnav.directions import NAMES
from gridnav.errors import ConfigError
from gridnav.files import AtomicFile, check_out_path
from gridnav.validate import check_choice, check_int

from .camera import AZIMUTH, ELEVATION
from .scene import COLORS, SENSOR_COLORS, Track, reading_colors

LAYOUTS = ("tree", "files")
HISTORY = ("agent/trail", "agent/contacts")
"""Entities logged as one row per new piece (a stretch of trail, a contact) and shown with a
visible time range from the timeline's start to the cursor (:func:`history_ranges`), Rerun's
idiom for trails: at any time the view draws every piece logged so far. A view of one's own
shows them with latest-at semantics (the newest piece alone) until it is given that range."""
TRAIL_Z = 0.02
"""Height of the trail above the floor, world units."""
INFLATED_Z = 0.005
"""Half the thickness of the inflated map's tiles (``world/inflated``), world units: flat on the floor."""
INFLATED_ALPHA = 150
"""Opacity of those tiles (of 255)."""
CONTACT_Z = 0.1
"""Height of the contact markers, world units (above the floor, below the sphere's centre)."""
RAY_RADIUS = 0.025
"""Ray line radius in the viewer, world units (disagreeing rays: twice that)."""
FOOTER_EPISODES = 256
"""Files of at most this many episodes end with Rerun's footer (a manifest of every chunk, for
random access). Rerun's file sink holds that manifest in memory until the file is closed and
roughly doubles it while writing it out: about 0.3 MB per grid episode and 0.6 MB per physics
one at the peak (10^4 grid episodes passed 1 GiB). Larger files are streamed without a footer
(the same rows, a valid .rrd: ``rerun rrd verify --check-footers false`` passes; Rerun's docs
say ``rerun rrd optimize`` can add a footer), so memory stays bounded by the episode being
logged (10^4 grid episodes: ~0.4 GB peak, see benchmarks/bench_memory.py)."""


@dataclass(frozen=True)
class RecordConfig:
    """How episodes are laid out in recordings."""

    layout: str = "tree"
    """``tree``: one file, episode i under ``episodes/{i}/``; ``files``: one file per episode
    (``name_000.rrd``, ``name_001.rrd``, ... beside ``path``), entities at the root."""
    application_id: str = "gridnav"
    """Rerun application id (the viewer groups recordings and blueprints by it)."""
    blueprint_tabs: int = 8
    """Episodes that get a tab in the default blueprint (the rest are in the entity tree)."""
    footer_episodes: int = FOOTER_EPISODES
    """Files of at most this many episodes end with Rerun's footer (see :data:`FOOTER_EPISODES`)."""

    def __post_init__(self):
        check_choice("layout", self.layout, LAYOUTS)
        if not isinstance(self.application_id, str) or not self.application_id:
            raise ConfigError("application_id", self.application_id, "a non-empty string")
        object.__setattr__(self, "blueprint_tabs", check_int("blueprint_tabs", self.blueprint_tabs, 1))
        object.__setattr__(self, "footer_episodes", check_int("footer_episodes", self.footer_episodes, 0))


def _rgba(rgb, a=255):
    return np.array([*rgb, a], dtype=np.uint8)


def _join(prefix: str, path: str) -> str:
    return f"{prefix}/{path}" if prefix else path


def history_ranges(timelines: Sequence[str] = ("step", "sim_time")):
    """Visible time ranges from the start of each of ``timelines`` to the time cursor: an
    entity given them in a view shows every row logged up to the cursor, not the latest alone."""
    import rerun.blueprint as rrb

    return rrb.VisibleTimeRanges([rrb.VisibleTimeRange(t, start=rrb.TimeRangeBoundary.infinite(),
                                                       end=rrb.TimeRangeBoundary.cursor_relative())
                                  for t in timelines])


def default_blueprint(prefixes: Sequence[str], titles: Sequence[str] | None = None, eyes=None):
    """A blueprint with, for each episode prefix, a 3D view beside the grid and physics sensor
    plots, the disagreement count and the log; one tab per episode when there are several. The
    3D view shows the :data:`HISTORY` entities up to the time cursor."""
    import rerun.blueprint as rrb

    tabs = []
    for k, p in enumerate(prefixes):
        root = f"/{p}" if p else "/"
        sub = (lambda s: f"/{p}/{s}") if p else (lambda s: f"/{s}")
        title = titles[k] if titles else (p or "episode")
        eye = None
        if eyes is not None:
            pos, target = eyes[k]
            eye = rrb.EyeControls3D(position=pos, look_target=target, eye_up=(0.0, 0.0, 1.0))
        view3d = rrb.Spatial3DView(origin=root, contents=["$origin/world/**", "$origin/agent/**", "$origin/expert/**"],
                                   name=f"{title}: 3D", line_grid=rrb.LineGrid3D(visible=False), eye_controls=eye,
                                   overrides={sub(e): history_ranges() for e in HISTORY})
        plots = rrb.Vertical(
            rrb.TimeSeriesView(origin=sub("sensors/grid"), name="grid sensors (free cells)"),
            rrb.TimeSeriesView(origin=sub("sensors/physics"), name="physics sensors (free cells)"),
            rrb.TimeSeriesView(origin=sub("sensors/disagreements"), name="rays that disagree"),
            rrb.TextLogView(origin=sub("log"), name="log"),
            row_shares=[3, 3, 2, 3],
        )
        tabs.append(rrb.Horizontal(view3d, plots, column_shares=[3, 2], name=title))
    body = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    return rrb.Blueprint(body, rrb.TimePanel(timeline="step"), collapse_panels=False)


def _static_world(rec, track: Track, prefix: str) -> None:
    import rerun as rr

    world = track.episode.world
    H, W = world.occupancy.shape
    j = lambda s: _join(prefix, s)  # noqa: E731
    rec.log(prefix or "/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(j("world/floor"), rr.Boxes3D(centers=[[W / 2, H / 2, -0.01]], half_sizes=[[W / 2, H / 2, 0.01]],
                                         colors=[_rgba(COLORS["floor"])], fill_mode="solid"), static=True)
    lines = [[[x, 0, 0.002], [x, H, 0.002]] for x in range(W + 1)] + [[[0, y, 0.002], [W, y, 0.002]] for y in range(H + 1)]
    rec.log(j("world/grid"), rr.LineStrips3D(np.array(lines, dtype=np.float32), radii=0.006, colors=[_rgba(COLORS["grid"])]), static=True)
    t, h = 0.06, 0.2
    rec.log(j("world/edge"), rr.Boxes3D(
        centers=[[W / 2, -t, h], [W / 2, H + t, h], [-t, H / 2, h], [W + t, H / 2, h]],
        half_sizes=[[W / 2 + 2 * t, t, h], [W / 2 + 2 * t, t, h], [t, H / 2, h], [t, H / 2, h]],
        colors=[_rgba(COLORS["rim"])], fill_mode="solid"), static=True)
    cells = track.obstacles.astype(np.float64)
    colors = np.where(track.is_wall[:, None], _rgba(COLORS["wall"])[None], _rgba(COLORS["obstacle"])[None])
    rec.log(j("world/obstacles"), rr.Boxes3D(
        centers=np.column_stack([cells + 0.5, np.full(len(cells), 0.5)]), half_sizes=[[0.5, 0.5, 0.5]],
        colors=colors, fill_mode="solid", class_ids=np.where(track.is_wall, 2, 1)), static=True)
    if len(track.inflated):  # an inflated map: the cells it adds, flat translucent tiles on the floor
        tiles = track.inflated.astype(np.float64)
        rec.log(j("world/inflated"), rr.Boxes3D(
            centers=np.column_stack([tiles + 0.5, np.full(len(tiles), INFLATED_Z)]), half_sizes=[[0.5, 0.5, INFLATED_Z]],
            colors=[_rgba(COLORS["inflated"], INFLATED_ALPHA)], fill_mode="solid"), static=True)
    rec.log(j("world"), rr.AnnotationContext([(1, "obstacle", tuple(COLORS["obstacle"])), (2, "wall", tuple(COLORS["wall"]))]),
            static=True)
    for key, cell in (("start", world.start), ("goal", world.goal)):
        rec.log(j(f"world/{key}"), rr.Points3D([[cell[0] + 0.5, cell[1] + 0.5, 0.05]], radii=0.35,
                                                colors=[_rgba(COLORS[key])], labels=[key], show_labels=True), static=True)
    path = np.column_stack([track.expert_path + 0.5, np.full(len(track.expert_path), 0.03)])
    rec.log(j("expert/path"), rr.LineStrips3D([path], radii=0.04, colors=[_rgba(COLORS["expert"])],
                                               labels=[f"expert ({len(path) - 1} moves)"]), static=True)
    rec.log(j("agent/body"), rr.Ellipsoids3D(half_sizes=[[track.radius] * 3], colors=[_rgba(COLORS["agent"])],
                                              fill_mode="solid"), static=True)
    for backend in ("grid", "physics"):
        rec.log(j(f"sensors/{backend}"), rr.SeriesLines(colors=SENSOR_COLORS, names=[f"{backend} {n}" for n in NAMES],
                                                        widths=[2.0] * 8), static=True)
    rec.log(j("sensors/disagreements"), rr.SeriesLines(colors=[COLORS["disagree"]], names=["disagreeing rays"]), static=True)


def _log_rays(rec, track: Track, rays, path: str, index) -> None:
    import rerun as rr

    S = len(rays.origins)
    z = track.radius
    o = np.column_stack([rays.origins, np.full(S, z)])
    e = np.concatenate([rays.ends, np.full((S, 8, 1), z)], axis=2)
    strips = np.ascontiguousarray(np.stack([np.broadcast_to(o[:, None, :], (S, 8, 3)), e], axis=2).reshape(S * 8, 2, 3))
    cols = np.concatenate([reading_colors(rays.readings), np.full((S, 8, 1), 255, np.uint8)], axis=2)
    cols[track.disagree] = _rgba(COLORS["disagree"])
    radii = np.where(track.disagree, 2 * RAY_RADIUS, RAY_RADIUS).astype(np.float32)
    lengths = [8] * S
    rec.send_columns(path, indexes=index,
                     columns=rr.LineStrips3D.columns(strips=strips, colors=cols.reshape(-1, 4),
                                                     radii=radii.reshape(-1)).partition(lengths))
    rec.send_columns(f"{path}/hits", indexes=index,
                     columns=rr.Points3D.columns(positions=e.reshape(-1, 3), colors=cols.reshape(-1, 4),
                                                 radii=np.full(S * 8, 0.06, np.float32)).partition(lengths))


def _step_text(track: Track) -> tuple[list[str], list[str]]:
    ep = track.episode
    texts, levels = [], []
    for s in range(track.steps):
        a = ep.actions[s]
        optimal = bool(ep.optimal[s] >> a & 1)
        texts.append(f"step {s}: {track.move_text(s)} -> {ep.statuses[s]}"
                     + ("" if optimal else "  (not optimal)"))
        levels.append("ERROR" if ep.statuses[s] == "collision" else "INFO" if optimal else "WARN")
    spl = ""
    if ep.outcome == "success" and ep.path_length > 0:
        spl = f", SPL {ep.optimal_cost / max(ep.path_length, ep.optimal_cost):.2f}"
    texts.append(f"outcome: {ep.outcome} after {track.steps} steps (optimal {ep.optimal_moves} moves{spl})")
    levels.append("INFO" if ep.outcome == "success" else "WARN")
    return texts, levels


def _strip_array(strips):
    """Line strips of different lengths as the Arrow array Rerun stores (no per-strip conversion)."""
    import pyarrow as pa
    import rerun as rr

    lengths = np.array([len(p) for p in strips], dtype=np.int32)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    flat = np.concatenate(strips).astype(np.float32).reshape(-1)
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    points = pa.FixedSizeListArray.from_arrays(pa.array(flat, type=pa.float32()), type=dtype.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), points, type=dtype)


@contextmanager
def _strict():
    """Rerun's strict mode while logging: a bad value raises (and the partial file is removed)
    instead of becoming a warning and a silently incomplete recording."""
    import rerun as rr

    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)


def log_track(rec, track: Track, prefix: str = "") -> None:
    """Log one episode into the RecordingStream ``rec`` under ``prefix`` ('' for the root)."""
    import rerun as rr

    j = lambda s: _join(prefix, s)  # noqa: E731
    _static_world(rec, track, prefix)
    S = track.states
    steps = np.arange(S)
    index = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=track.times)]
    r = track.radius
    centers = np.column_stack([track.positions, np.full(S, r)])
    rec.send_columns(j("agent/body"), indexes=index, columns=rr.Ellipsoids3D.columns(centers=centers))
    if len(track.sub_positions):
        sub = np.column_stack([track.sub_positions, np.full(len(track.sub_positions), r)])
        rec.send_columns(j("agent/body"), indexes=[rr.TimeColumn("sim_time", duration=track.sub_times)],
                         columns=rr.Ellipsoids3D.columns(centers=sub))
    trails = []
    for s in range(S):  # each state's own stretch; the blueprint shows them all up to the cursor
        pts = track.trail_step(s)
        pts = np.repeat(pts[:1], 2, axis=0) if len(pts) < 2 else pts
        trails.append(np.column_stack([pts, np.full(len(pts), TRAIL_Z)]))
    trails = _strip_array(trails)
    rec.send_columns(j("agent/trail"), indexes=index,
                     columns=rr.LineStrips3D.columns(strips=trails, radii=np.full(S, 0.03, np.float32),
                                                     colors=np.tile(_rgba(COLORS["trail"]), (S, 1))))
    _log_contacts(rec, track, j("agent/contacts"))
    sets = [("grid", track.grid), ("physics", track.physics)]
    for backend, rays in sets:
        if rays is None:
            continue
        _log_rays(rec, track, rays, j(f"agent/rays/{backend}"), index)
        rec.send_columns(j(f"sensors/{backend}"), indexes=index,
                         columns=rr.Scalars.columns(scalars=rays.readings.reshape(-1)).partition([8] * S))
    rec.send_columns(j("sensors/disagreements"), indexes=index,
                     columns=rr.Scalars.columns(scalars=track.disagree.sum(axis=1).astype(np.float64)))
    texts, levels = _step_text(track)
    rec.send_columns(j("log"), indexes=index, columns=rr.TextLog.columns(text=texts, level=levels))


def _log_contacts(rec, track: Track, path: str) -> None:
    """One row per contact: a point on the touched surface labelled with the solver's impulse
    (on ``step``: the state after the move; on ``sim_time``: when it began); the blueprint
    shows every row up to the cursor (:data:`HISTORY`)."""
    import rerun as rr

    C = len(track.contacts)
    if not C:
        return
    pts = np.column_stack([track.contacts, np.full(C, CONTACT_Z)])
    labels = [f"impulse {v:.3f}" for v in track.contact_impulse]
    index = [rr.TimeColumn("step", sequence=track.contact_step + 1),
             rr.TimeColumn("sim_time", duration=track.contact_time)]
    rec.send_columns(path, indexes=index,
                     columns=rr.Points3D.columns(positions=pts, labels=labels, radii=np.full(C, 0.08, np.float32),
                                                 colors=np.tile(_rgba(COLORS["contact"]), (C, 1))))


def _eye(track: Track):
    """A viewer camera like the video's 3D view (from the south-south-west, looking down)."""
    H, W = track.episode.world.occupancy.shape
    target = (W / 2, H / 2, 0.0)
    d = 1.25 * max(W, H)
    az, el = np.radians(AZIMUTH), np.radians(ELEVATION)
    pos = (target[0] + d * np.cos(el) * np.cos(az), target[1] + d * np.cos(el) * np.sin(az), d * np.sin(el))
    return tuple(float(v) for v in pos), target


def _drain(items: list) -> Iterator:
    """The items of ``items``, each removed from the list as it is handed out."""
    while items:
        yield items.pop(0)


def _write_one(path: Path, tracks: Iterator[Track], first: int, prefix_of, title_of, count: int,
               config: RecordConfig, progress, done: list, total: int) -> None:
    """Write the next ``count`` tracks of ``tracks`` (episodes ``first``...) to ``path``, one
    at a time: only the first ``blueprint_tabs`` (for the blueprint) and the one being logged
    are held."""
    import rerun as rr

    from gridnav.interrupts import check as check_interrupt

    with AtomicFile(path, ".rrd") as tmp, _strict():
        rec = rr.RecordingStream(config.application_id, recording_id=str(uuid.uuid4()))
        try:
            head = list(islice(tracks, min(count, config.blueprint_tabs)))
            ids = range(first, first + len(head))
            bp = default_blueprint([prefix_of(i) for i in ids], [title_of(i, t) for i, t in zip(ids, head)],
                                   [_eye(t) for t in head])
            rec.save(tmp, write_footer=count <= config.footer_episodes)
            rec.send_blueprint(bp, make_active=True, make_default=True)
            rec.send_recording_name(title_of(first, head[0]) if count == 1 else f"{count} episodes")
            logged = 0
            rest = islice(tracks, count - len(head))
            for i, track in enumerate(chain(_drain(head), rest), first):  # each track held only while logged
                log_track(rec, track, prefix_of(i))
                logged += 1
                done[0] += 1
                if progress is not None:
                    progress(done[0], total)
                check_interrupt()
            if logged != count:
                raise ConfigError("tracks", first + logged, f"{first + count} episodes (as many as announced)")
            try:
                rec.flush()
            except RuntimeError as exc:  # Rerun's file writer died: a write failed (disk full, ...)
                raise OSError(None, f"the recording could not be written ({exc})", str(path)) from None
        finally:
            rec.disconnect()  # closes the file (and writes its footer) before the rename


def episode_files(path, n: int) -> list[Path]:
    """The per-episode files of the ``files`` layout for ``path`` (``x.rrd`` -> ``x_000.rrd``...)."""
    p = Path(path)
    suffix = p.suffix or ".rrd"
    return [p.with_name(f"{p.stem}_{i:03d}{suffix}") for i in range(n)]


def record_episodes(tracks: Iterable[Track], path, config: RecordConfig = RecordConfig(),
                    titles: Sequence[str] | None = None,
                    progress: Callable[[int, int], None] | None = None, total: int | None = None) -> list[Path]:
    """Write ``tracks`` (see :func:`viz.scene.build_track`) to ``path`` (layout ``tree``) or to
    one file each (layout ``files``); returns the files written. ``titles[i]`` names episode i
    in the blueprint (default ``episode i (backend, outcome)``). ``tracks`` may be any iterable
    (e.g. a generator that builds each episode's track on demand) when ``total`` says how many
    it yields: tracks are then logged as they come and memory does not grow with their number."""
    path = check_out_path(path, ".rrd")
    if total is None:
        tracks = list(tracks)
        total = len(tracks)
    if total < 1:
        raise ConfigError("tracks", total, "at least one episode")
    if titles is None:
        title_of = lambda i, t: f"episode {i} ({t.backend}, {t.episode.outcome})"  # noqa: E731
    else:
        title_of = lambda i, t: titles[i]  # noqa: E731
    done = [0]
    it = iter(tracks)
    if config.layout == "tree":
        _write_one(path, it, 0, lambda i: f"episodes/{i}", title_of, total, config, progress, done, total)
        return [path]
    files = episode_files(path, total)
    for f in files:
        check_out_path(f, ".rrd")
    written: list[Path] = []
    try:
        for i, f in enumerate(files):
            _write_one(f, it, i, lambda i: "", title_of, 1, config, progress, done, total)
            written.append(f)
    except BaseException:
        for f in written:
            f.unlink(missing_ok=True)
        raise
    return written
