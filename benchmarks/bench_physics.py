"""Physics timings on one core: the dynamic world beside the old kinematic twin and the grid.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_physics.py [--worlds 200] [--sensor-worlds 20]
        [--drives 20000] [--repeat 5] [--twin-commit 25daeda]

The kinematic twin is the PhysicsWorld the dynamic one replaced (a kinematic agent moved along
an analytic path, one swept query per move). It is not kept in the tree: this script loads
``physics/world.py`` and ``physics/config.py`` from git at ``--twin-commit`` into a temporary
package (needs git and the repository's history; skipped with a note otherwise).

Expert: no-corner-cut A* paths in the paper's worlds (planned outside the timing) driven
through ``step``; episodes per second with the world built once and built per episode, and
pymunk steps per second during the moves. Goal: >= 100 dynamic episodes/s.
Drive: ``PhysicsWorld.drive`` commands at max speed in random directions, one control period
each; pymunk steps per second and simulated seconds per wall second, beside bare
``space.step`` calls on the same space.
Sensors: 8-ray reads per second of ``read_sensors`` against 8 raw ``segment_query_first`` calls.
Each figure is the best of ``--repeat`` interleaved repeats; times are wall-clock on a machine
that may be shared, so compare ratios within one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gridnav import WorldConfig, astar, generate_world, grid_sensors
from gridnav.backend import GridBackend
from physics import PhysicsWorld
from physics.geometry import SENSOR_FILTER
from physics.replay import path_actions

ROOT = Path(__file__).resolve().parents[1]


def load_twin(commit: str):
    """The old kinematic physics package at ``commit`` (a module with PhysicsWorld), or None."""
    tmp = Path(tempfile.mkdtemp(prefix="kinematic_twin_")) / "kinematic_twin"
    tmp.mkdir()
    try:
        for name in ("world.py", "config.py"):
            src = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:physics/{name}"], check=True,
                                 capture_output=True, text=True).stdout
            (tmp / name).write_text(src)
    except (OSError, subprocess.CalledProcessError) as e:
        print(f"(kinematic twin skipped: {e})")
        return None
    (tmp / "__init__.py").write_text("")
    spec = importlib.util.spec_from_file_location("kinematic_twin", tmp / "__init__.py",
                                                  submodule_search_locations=[str(tmp)])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["kinematic_twin"] = pkg
    spec.loader.exec_module(pkg)
    from kinematic_twin import world  # noqa: E402  (the package registered above)

    return world


def timed(fns, repeat: int) -> dict:
    res = {f.__name__: math.inf for f in fns}
    for _ in range(repeat):
        for f in fns:
            t = time.perf_counter()
            f()
            res[f.__name__] = min(res[f.__name__], time.perf_counter() - t)
    return res


class StepCounter:
    """Counts ``space.step`` calls of a world (wraps the instance's method)."""

    def __init__(self, pw):
        self.n = 0
        real = pw.space.step

        def step(dt):
            self.n += 1
            real(dt)

        pw.space.step = step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=200, help="worlds for the expert episodes")
    ap.add_argument("--sensor-worlds", type=int, default=20, help="worlds whose free cells are sensed")
    ap.add_argument("--drives", type=int, default=20000, help="drive commands timed")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--twin-commit", default="25daeda", help="git commit of the kinematic twin")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg = WorldConfig()  # the paper's worlds: 20x20, obstacle probability 0.1, free rule
    twin = load_twin(args.twin_commit)

    # ------------------------------------------------------------------ expert episodes
    worlds, paths = [], []
    while len(worlds) < args.worlds:
        w = generate_world(cfg, rng)
        try:
            p = astar(w.occupancy, w.start, w.goal, "no-corner-cut")
        except Exception:  # no path under no-corner-cut: skip this world
            continue
        worlds.append(w)
        paths.append(path_actions(p))
    moves = sum(len(a) for a in paths)
    kinds = {"dynamic": PhysicsWorld}
    if twin is not None:
        kinds["kinematic twin"] = twin.PhysicsWorld
    built = {k: [cls(w) for w in worlds] for k, cls in kinds.items()}
    gbs = [GridBackend(w, "no-corner-cut") for w in worlds]

    def episodes(pws):
        def run():
            for pw, acts in zip(pws, paths):
                pw.reset(pw.world.start)
                for a in acts:
                    pw.step(a)
        return run

    def episodes_built(cls):
        def run():
            for w, acts in zip(worlds, paths):
                pw = cls(w)
                for a in acts:
                    pw.step(a)
        return run

    fns = []
    for k, cls in kinds.items():
        f = episodes(built[k])
        f.__name__ = f"{k} once"
        g = episodes_built(cls)
        g.__name__ = f"{k} per episode"
        fns += [f, g]
    grid = episodes(gbs)
    grid.__name__ = "grid backend"
    fns.append(grid)
    # sim steps and outcomes of one pass (outside the timing)
    sims, arrived = {}, {}
    for k in kinds:
        counters = [StepCounter(pw) for pw in built[k]]
        statuses = []
        for pw, acts in zip(built[k], paths):
            pw.reset(pw.world.start)
            statuses += [pw.step(a).status for a in acts]
        sims[k] = sum(c.n for c in counters)
        arrived[k] = statuses.count("arrived") / len(statuses)
        built[k][:] = [kinds[k](w) for w in worlds]  # fresh worlds, unwrapped step
    t = timed(fns, args.repeat)
    n = len(worlds)
    print(f"expert: {n} paper worlds, no-corner-cut A* paths, {moves} moves ({moves / n:.1f} per episode); "
          f"best of {args.repeat}")
    print(f"{'':36s} {'episodes/s':>11s} {'moves/s':>9s} {'pymunk steps/s':>15s} {'steps/move':>11s} {'arrived':>8s}")
    for k in kinds:
        for suffix in ("once", "per episode"):
            sec = t[f"{k} {suffix}"]
            label = f"{k} (world built {suffix})"
            print(f"{label:36s} {n / sec:11,.0f} {moves / sec:9,.0f} {sims[k] / sec:15,.0f} "
                  f"{sims[k] / moves:11.1f} {arrived[k]:8.2%}")
    print(f"{'grid backend':36s} {n / t['grid backend']:11,.0f} {moves / t['grid backend']:9,.0f}")

    # ------------------------------------------------------------------ drive
    pws = [PhysicsWorld(w) for w in worlds[:20]]
    per = max(1, args.drives // len(pws))
    ang = rng.uniform(0, 2 * math.pi, per)
    vmax = pws[0].config.max_speed
    cmds = [(vmax * math.cos(a), vmax * math.sin(a)) for a in ang.tolist()]
    dt = pws[0].config.dt
    sub = pws[0].config.substeps
    h = pws[0].config.substep_dt

    def drive():
        for pw in pws:
            pw.reset(pw.world.start)
            d = pw.drive
            for c in cmds:
                d(c, dt)

    def bare_step():
        for pw in pws:
            pw.reset(pw.world.start)
            s, ctrl = pw.space.step, pw.control_body
            for c in cmds:
                ctrl.velocity = c
                for _ in range(sub):
                    s(h)

    t = timed([drive, bare_step], args.repeat)
    steps = len(pws) * per * sub
    print(f"\ndrive: {len(pws) * per} commands of {dt:g} s ({sub} pymunk steps) at {vmax:g} cells/s in random "
          f"directions, {len(pws)} paper worlds; best of {args.repeat}")
    print(f"{'':36s} {'commands/s':>11s} {'pymunk steps/s':>15s} {'sim s / s':>10s}")
    for name, key in (("PhysicsWorld.drive", "drive"), ("bare space.step (same commands)", "bare_step")):
        sec = t[key]
        print(f"{name:36s} {len(pws) * per / sec:11,.0f} {steps / sec:15,.0f} {steps * h / sec:10,.1f}")

    # ------------------------------------------------------------------ sensors
    setups = []
    for _ in range(args.sensor_worlds):
        w = generate_world(cfg, rng)
        pw = PhysicsWorld(w)
        ys, xs = np.nonzero(~w.occupancy)
        cells = np.stack([xs, ys], 1)
        reach = pw.sensors._reach
        rays = [(reach * dx, reach * dy) for dx, dy in
                ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))]
        setups.append((w, pw, cells, (cells + 0.5).tolist(), rays))
    n_points = sum(len(s[2]) for s in setups)

    def raw_batch():
        for _, pw, _, pts, rays in setups:
            q = pw.space.segment_query_first
            for ox, oy in pts:
                p = (ox, oy)
                for ex, ey in rays:
                    q(p, (ox + ex, oy + ey), 0.0, SENSOR_FILTER)

    def physics_batch():
        for _, pw, _, pts, _ in setups:
            pw.read_sensors(pts)

    def physics_single():
        for _, pw, _, _, _ in setups:
            read = pw.read_sensors
            for _ in range(200):
                read()

    def grid_batch():
        for w, _, cells, _, _ in setups:
            grid_sensors(w.occupancy, cells)

    physics_batch()
    grid_batch()
    t = timed([raw_batch, physics_batch, physics_single, grid_batch], args.repeat)
    print(f"\nsensors: {len(setups)} paper worlds, {n_points} free cell centres, 8 rays each; best of {args.repeat}")
    print(f"{'':36s} {'reads/s':>11s} {'us/read':>9s} {'vs raw':>7s}")
    for name, key, cnt in (("raw 8 x segment_query_first", "raw_batch", n_points),
                           ("physics read_sensors(points)", "physics_batch", n_points),
                           ("physics read_sensors() (agent)", "physics_single", 200 * len(setups)),
                           ("grid grid_sensors(cells)", "grid_batch", n_points)):
        sec = t[key]
        ratio = f"{(sec / cnt) / (t['raw_batch'] / n_points):6.2f}x" if key != "grid_batch" else "      -"
        print(f"{name:36s} {cnt / sec:11,.0f} {1e6 * sec / cnt:9.2f} {ratio}")


if __name__ == "__main__":
    main()
