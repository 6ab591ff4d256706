"""A Gymnasium wrapper that logs every episode of a gridnav environment to a Rerun recording.

``RerunRecorder(env, path)`` wraps any gridnav env (GridNav-v0, PhysicsNav-v0,
PhysicsNavContinuous-v0); each episode goes under ``episodes/{k}/`` of one .rrd, with the entity
paths of :mod:`viz.record`::

    world/obstacles      Boxes3D, static: a unit cube per blocked cell (class 1)
    world/start, world/goal  Points3D, static
    agent/body           Ellipsoids3D: the agent's centre after each step (z = its radius)
    agent/trail          LineStrips3D: per step, the segment from the previous centre to this
                         one; the blueprint's 3D view shows every segment up to the time cursor
                         (:func:`viz.record.history_ranges`): the centres so far
    agent/rays/physics   LineStrips3D: the 8 sensor rays after each step (physics envs; the
                         grid env's under agent/rays/grid), their ends in ``.../hits``
    reward, action       Scalars: the step's reward; the action (a move index, or vx and vy)
    log                  TextLog: each step's action, reward and info; the outcome last

Timeline ``step`` (state 0 = after reset). A default blueprint gives each episode a tab: its 3D
view beside the reward, the action and the log. The recording is written when the wrapper is
closed (to a temporary name, renamed into place): nothing is logged from inside the environment,
and an episode still running at ``close`` is logged as far as it went.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import gymnasium as gym
import numpy as np

from gridnav.directions import DX, DY, NAMES
from gridnav.files import AtomicFile, check_out_path

from .record import TRAIL_Z, _rgba, _strict, history_ranges
from .scene import COLORS

_DIRS = np.stack([DX, DY], axis=1).astype(np.float64)


class RerunRecorder(gym.Wrapper):
    """Logs each episode of ``env`` (world, agent centre and trail, rays, reward, action, info)
    to the Rerun file ``path`` (``.rrd``), written on :meth:`close`. ``max_episodes``: episodes
    kept (the first ones); ``application_id``: Rerun's."""

    def __init__(self, env: gym.Env, path, max_episodes: int = 100, application_id: str = "gridnav"):
        super().__init__(env)
        self.path = check_out_path(path, ".rrd")
        self.max_episodes = int(max_episodes)
        self.application_id = application_id
        self.episodes: list[dict] = []
        self._current: dict | None = None

    # -- collection (no Rerun calls here) ------------------------------------
    def _state(self) -> tuple[tuple[float, float], np.ndarray | None]:
        u = self.env.unwrapped
        readings = getattr(u, "readings", None)
        if readings is None and getattr(u, "_tables", None) is not None:  # the grid env
            x, y = u.cell
            readings = u._tables.sensors[y, x].astype(np.float64)
        return tuple(float(v) for v in u.position), None if readings is None else np.array(readings, dtype=np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._finish()
        if len(self.episodes) < self.max_episodes:
            u = self.env.unwrapped
            pos, rays = self._state()
            physics = getattr(u, "physics_world", None)
            self._current = {"world": u.world, "positions": [pos], "readings": [rays], "rewards": [], "actions": [],
                             "texts": [f"reset: world {getattr(u, 'world_index', -1)}, start {tuple(u.world.start)}"],
                             "radius": physics.config.agent_radius if physics is not None else 0.3,
                             "rays": "physics" if physics is not None else "grid", "outcome": "running"}
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        ep = self._current
        if ep is not None:
            pos, rays = self._state()
            ep["positions"].append(pos)
            ep["readings"].append(rays)
            ep["rewards"].append(float(reward))
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            ep["actions"].append(a)
            move = NAMES[int(a[0])] if a.size == 1 else f"v = ({a[0]:+.2f}, {a[1]:+.2f})"
            flags = [k for k in ("is_success", "collision") if info.get(k)]
            ep["texts"].append(f"step {len(ep['rewards'])}: {move}, reward {reward:+.3f}"
                               + (f" ({', '.join(flags)})" if flags else ""))
            if terminated or truncated:
                ep["outcome"] = ("success" if info.get("is_success") else "collision" if info.get("collision")
                                 else "truncated" if truncated else "terminated")
                ep["texts"][-1] += f"; outcome: {ep['outcome']}"
                self._finish()
        return obs, reward, terminated, truncated, info

    def _finish(self) -> None:
        if self._current is not None:
            self.episodes.append(self._current)
            self._current = None

    # -- writing -------------------------------------------------------------
    def close(self):
        self._finish()
        if self.episodes:
            write_episodes(self.episodes, self.path, self.application_id)
        super().close()


def write_episodes(episodes: list[dict], path, application_id: str = "gridnav") -> Path:
    """Write the episodes a :class:`RerunRecorder` collected to ``path``; returns it."""
    import rerun as rr

    path = check_out_path(path, ".rrd")
    with AtomicFile(path, ".rrd") as tmp, _strict():
        rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
        try:
            rec.save(tmp)
            rec.send_blueprint(_blueprint(len(episodes)), make_active=True, make_default=True)
            rec.send_recording_name(f"{len(episodes)} env episodes")
            for k, ep in enumerate(episodes):
                _log_episode(rec, ep, f"episodes/{k}")
            rec.flush()
        finally:
            rec.disconnect()
    return path


def _blueprint(n: int):
    """One tab per episode: its 3D view (the trail shown up to the time cursor) beside the
    reward and action plots and the log."""
    import rerun.blueprint as rrb

    tabs = []
    for k in range(n):
        p = f"/episodes/{k}"
        view3d = rrb.Spatial3DView(origin=p, name=f"episode {k}: 3D", line_grid=rrb.LineGrid3D(visible=False),
                                   overrides={f"{p}/agent/trail": history_ranges(("step",))})
        plots = rrb.Vertical(rrb.TimeSeriesView(origin=f"{p}/reward", name="reward"),
                             rrb.TimeSeriesView(origin=f"{p}/action", name="action"),
                             rrb.TextLogView(origin=f"{p}/log", name="log"))
        tabs.append(rrb.Horizontal(view3d, plots, column_shares=[3, 2], name=f"episode {k}"))
    return rrb.Blueprint(tabs[0] if n == 1 else rrb.Tabs(*tabs), rrb.TimePanel(timeline="step"), collapse_panels=False)


def _log_episode(rec, ep: dict, prefix: str) -> None:
    import rerun as rr

    j = lambda s: f"{prefix}/{s}"  # noqa: E731
    world = ep["world"]
    rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ys, xs = np.nonzero(world.occupancy)
    cells = np.column_stack([xs, ys]).astype(np.float64)
    rec.log(j("world/obstacles"), rr.Boxes3D(centers=np.column_stack([cells + 0.5, np.full(len(cells), 0.5)]),
                                             half_sizes=[[0.5, 0.5, 0.5]], colors=[_rgba(COLORS["obstacle"])],
                                             fill_mode="solid", class_ids=np.ones(len(cells), np.uint16)), static=True)
    for key, cell in (("start", world.start), ("goal", world.goal)):
        rec.log(j(f"world/{key}"), rr.Points3D([[cell[0] + 0.5, cell[1] + 0.5, 0.05]], radii=0.35,
                                                colors=[_rgba(COLORS[key])], labels=[key]), static=True)
    r = ep["radius"]
    rec.log(j("agent/body"), rr.Ellipsoids3D(half_sizes=[[r] * 3], colors=[_rgba(COLORS["agent"])], fill_mode="solid"),
            static=True)
    pos = np.asarray(ep["positions"], dtype=np.float64)
    S = len(pos)
    index = [rr.TimeColumn("step", sequence=np.arange(S))]
    rec.send_columns(j("agent/body"), indexes=index, columns=rr.Ellipsoids3D.columns(
        centers=np.column_stack([pos, np.full(S, r)])))
    ends = np.column_stack([pos, np.full(S, TRAIL_Z)])
    segments = np.stack([np.vstack([ends[:1], ends[:-1]]), ends], axis=1)  # step s: centre s-1 to s (0: the start)
    rec.send_columns(j("agent/trail"), indexes=index, columns=rr.LineStrips3D.columns(
        strips=segments, radii=np.full(S, 0.03, np.float32), colors=np.tile(_rgba(COLORS["trail"]), (S, 1))))
    for s in range(S):
        rec.set_time("step", sequence=s)
        readings = ep["readings"][s]
        if readings is not None:
            ends = pos[s] + (readings[:, None] + 0.5) * _DIRS  # distance = (reading + 0.5) step lengths
            z = 0.15
            strips = [[[pos[s, 0], pos[s, 1], z], [e[0], e[1], z]] for e in ends]
            rec.log(j(f"agent/rays/{ep['rays']}"), rr.LineStrips3D(strips, radii=0.025))
            rec.log(j(f"agent/rays/{ep['rays']}/hits"), rr.Points3D(np.column_stack([ends, np.full(8, z)]), radii=0.06))
        rec.log(j("log"), rr.TextLog(ep["texts"][s]))
    if ep["rewards"]:
        steps = [rr.TimeColumn("step", sequence=np.arange(1, S))]
        rec.send_columns(j("reward"), indexes=steps, columns=rr.Scalars.columns(scalars=np.asarray(ep["rewards"])))
        acts = np.asarray(ep["actions"], dtype=np.float64)
        width = acts.shape[1]
        rec.send_columns(j("action"), indexes=steps,
                         columns=rr.Scalars.columns(scalars=acts.reshape(-1)).partition([width] * len(acts)))
