"""Physics sensor and expert timings, beside the grid backend's, on one core.

    .venv/bin/python benchmarks/bench_physics.py [--worlds 200] [--sensor-worlds 20] [--repeat 5]

Sensors: 8-ray reads per second of ``PhysicsWorld.read_sensors`` against 8 raw
``space.segment_query_first`` calls (zero radius, the same endpoints and filter) from the same
points, in the same run; batched (all free cell centres of a world in one call) and single (the
agent's own centre, no argument, as a rollout calls it). Target: <= 1.2x the raw cost.
Expert: no-corner-cut A* paths (planned outside the timing) driven through ``step``, episodes
per second with and without building the PhysicsWorld. Target: >= 200 episodes/s.
Each figure is the best of ``--repeat`` interleaved repeats; times are wall-clock on a machine
that may be shared, so compare ratios within one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gridnav import WorldConfig, astar, generate_world, grid_sensors
from gridnav.backend import GridBackend
from physics import PhysicsWorld
from physics.replay import path_actions
from physics.world import SENSOR_FILTER


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=200, help="worlds for the expert episodes")
    ap.add_argument("--sensor-worlds", type=int, default=20, help="worlds whose free cells are sensed")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg = WorldConfig()  # the paper's worlds: 20x20, obstacle probability 0.1, free rule

    # ------------------------------------------------------------------ sensors
    setups = []
    for _ in range(args.sensor_worlds):
        w = generate_world(cfg, rng)
        pw = PhysicsWorld(w)
        ys, xs = np.nonzero(~w.occupancy)
        cells = np.stack([xs, ys], 1)
        rays = [(pw._reach * dx, pw._reach * dy) for _, _, dx, dy in [(0, 0, *d) for d in
                ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))]]
        setups.append((w, pw, cells, cells + 0.5, (cells + 0.5).tolist(), rays, GridBackend(w)))
    n_points = sum(len(s[2]) for s in setups)
    singles = 200  # single reads per world

    def raw_batch():
        for _, pw, _, _, pts, rays, _ in setups:
            q = pw.space.segment_query_first
            for ox, oy in pts:
                p = (ox, oy)
                for ex, ey in rays:
                    q(p, (ox + ex, oy + ey), 0.0, SENSOR_FILTER)

    def physics_batch():
        for _, pw, _, pts, _, _, _ in setups:
            pw.read_sensors(pts)

    def raw_single():
        for _, pw, _, _, _, rays, _ in setups:
            q, body = pw.space.segment_query_first, pw.agent_body
            for _ in range(singles):
                c = body.position
                ox, oy = c.x, c.y
                p = (ox, oy)
                for ex, ey in rays:
                    q(p, (ox + ex, oy + ey), 0.0, SENSOR_FILTER)

    def physics_single():
        for _, pw, _, _, _, _, _ in setups:
            read = pw.read_sensors
            for _ in range(singles):
                read()

    def grid_batch():
        for w, _, cells, _, _, _, _ in setups:
            grid_sensors(w.occupancy, cells)

    def grid_single():
        for _, _, _, _, _, _, gb in setups:
            for _ in range(singles):
                gb.read_sensors()

    physics_batch()  # warm-up (numba, caches)
    grid_batch()
    grid_single()
    fns = [raw_batch, physics_batch, raw_single, physics_single, grid_batch, grid_single]
    res = {f.__name__: [] for f in fns}
    for _ in range(args.repeat):
        for f in fns:
            res[f.__name__].append(best(f, 1))
    t = {k: min(v) for k, v in res.items()}
    n_single = singles * len(setups)
    print(f"sensors: {len(setups)} paper worlds, {n_points} free cell centres, 8 rays each; best of {args.repeat}")
    print(f"{'':34s} {'reads/s':>12s} {'us/read':>9s} {'vs raw':>7s}")
    rows = [("raw 8 x segment_query_first", t["raw_batch"], n_points, t["raw_batch"]),
            ("physics read_sensors(points)", t["physics_batch"], n_points, t["raw_batch"]),
            ("raw 8 x query, agent centre", t["raw_single"], n_single, t["raw_single"]),
            ("physics read_sensors()", t["physics_single"], n_single, t["raw_single"]),
            ("grid grid_sensors(cells)", t["grid_batch"], n_points, None),
            ("grid GridBackend.read_sensors()", t["grid_single"], n_single, None)]
    for name, sec, n, base in rows:
        ratio = f"{sec / base:6.2f}x" if base else "      -"
        print(f"{name:34s} {n / sec:12,.0f} {1e6 * sec / n:9.2f} {ratio}")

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
    pws = [PhysicsWorld(w) for w in worlds]
    gbs = [GridBackend(w, "no-corner-cut") for w in worlds]
    moves = sum(len(a) for a in paths)

    def physics_episodes():
        for pw, acts in zip(pws, paths):
            pw.reset(pw.world.start)
            for a in acts:
                pw.step(a)

    def physics_episodes_built():
        for w, acts in zip(worlds, paths):
            pw = PhysicsWorld(w)
            for a in acts:
                pw.step(a)

    def grid_episodes():
        for gb, acts in zip(gbs, paths):
            gb.reset(gb.world.start)
            for a in acts:
                gb.step(a)

    physics_episodes()
    fns = [physics_episodes, physics_episodes_built, grid_episodes]
    res = {f.__name__: [] for f in fns}
    for _ in range(args.repeat):
        for f in fns:
            res[f.__name__].append(best(f, 1))
    t = {k: min(v) for k, v in res.items()}
    n = len(worlds)
    print(f"\nexpert: {n} paper worlds, no-corner-cut A* paths, {moves} moves ({moves / n:.1f} per episode); "
          f"best of {args.repeat}")
    print(f"{'':34s} {'episodes/s':>12s} {'moves/s':>10s}")
    for name, key in (("physics (world built once)", "physics_episodes"),
                      ("physics (world built per episode)", "physics_episodes_built"),
                      ("grid backend", "grid_episodes")):
        print(f"{name:34s} {n / t[key]:12,.0f} {moves / t[key]:10,.0f}")


if __name__ == "__main__":
    main()
