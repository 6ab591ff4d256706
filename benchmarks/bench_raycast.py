"""The fast caster (physics/raycast.py) against the segment-query sensor (physics/sensors.py), same run.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_raycast.py [--worlds 20] [--points 400] [--repeat 3]

Paper-like worlds (20 x 20, obstacle probability 0.2, 2 walls). Two point sets per world:
uniform in the free cells ("free") and on lattice diagonals off cell centres ("diagonal", the
rays that take the sensor's exact path). Rays per second of ``PhysicsWorld.read_sensors``
(one call per world with all its points), of ``cast_rays`` (one call per world) and of
``cast_rays_batch`` (one call for all worlds); every fast reading is checked equal to the
sensor's, bit for bit. Each figure is the best of ``--repeat`` interleaved repeats, wall clock,
one core; on a shared machine compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from gridnav import WorldConfig, generate_world
from physics import PhysicsWorld
from physics.raycast import cast_rays, cast_rays_batch


def point_sets(world, rng, count: int) -> dict:
    ys, xs = np.nonzero(~world.occupancy)
    i = rng.integers(len(xs), size=count)
    free = np.stack([xs[i], ys[i]], 1) + rng.uniform(0.05, 0.95, size=(count, 2))
    d = rng.uniform(-0.45, 0.45, size=count)
    sign = np.where(rng.random(count) < 0.5, 1.0, -1.0)
    diagonal = np.stack([xs[i] + 0.5 + d, ys[i] + 0.5 + sign * d], 1)
    return {"free": free, "diagonal": diagonal}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=20)
    ap.add_argument("--points", type=int, default=400, help="points per world and point set")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cfg = WorldConfig(size=20, obstacle_prob=0.2, wall_count=2)
    worlds = [generate_world(cfg, rng) for _ in range(args.worlds)]
    sets = [point_sets(w, rng, args.points) for w in worlds]
    occ = np.stack([w.occupancy for w in worlds])
    cast_rays_batch(occ, np.zeros(1, dtype=np.int64), sets[0]["free"][:1], 8)  # compile / load the cache
    print(f"{args.worlds} worlds 20x20, {args.points} points each per set; best of {args.repeat}; rays/s")
    print(f"{'rays':>4s} {'points':>9s} {'segment-query sensor':>21s} {'cast_rays':>12s} {'cast_rays_batch':>16s} {'speed-up':>9s}")
    for n in (8, 16, 32):
        pws = [PhysicsWorld(w, rays=n) for w in worlds]
        for name in ("free", "diagonal"):
            pts = [s[name] for s in sets]
            idx = np.repeat(np.arange(args.worlds), args.points)
            flat = np.concatenate(pts)
            best = {"sensor": math.inf, "fast": math.inf, "batch": math.inf}
            for _ in range(args.repeat):
                t = time.perf_counter()
                seg = [pw.read_sensors(p) for pw, p in zip(pws, pts)]
                best["sensor"] = min(best["sensor"], time.perf_counter() - t)
                t = time.perf_counter()
                fast = [cast_rays(w.occupancy, p, n) for w, p in zip(worlds, pts)]
                best["fast"] = min(best["fast"], time.perf_counter() - t)
                t = time.perf_counter()
                batch = cast_rays_batch(occ, idx, flat, n)
                best["batch"] = min(best["batch"], time.perf_counter() - t)
            assert all(np.array_equal(a, b) for a, b in zip(seg, fast)), "cast_rays differs from the sensor"
            assert np.array_equal(np.concatenate(seg), batch), "cast_rays_batch differs from the sensor"
            rays = flat.shape[0] * n
            r = {k: rays / v for k, v in best.items()}
            print(f"{n:4d} {name:>9s} {r['sensor']:21,.0f} {r['fast']:12,.0f} {r['batch']:16,.0f} "
                  f"{r['batch'] / r['sensor']:8,.0f}x")


if __name__ == "__main__":
    main()
