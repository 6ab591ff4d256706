"""Dataset generation speed: paper-10k with each expert (paper, the presets' default; bearing;
astar-goal), CPU seconds per run on one core and the same table on 2 workers; the legacy expert
against a plain per-cell Python implementation of the same generation, timed in the same run;
a streamed Parquet write.

    .venv/bin/python benchmarks/bench_dataset.py [--big-runs 1000000]

Prints per-run cost (CPU time of this process: other load on the machine inflates wall time
more than CPU time; the load average is printed beside), rows/s and the ratio. The Python
reference (of the astar-goal expert) draws the same uniforms (NumPy's SeedSequence children) and
must produce the identical table; the script checks it. Target: the paper expert at most 20 us
of CPU per run.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import resource
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

from gridnav.dataset import PRESETS, DatasetConfig, generate_dataset, run_rng, write_dataset
from gridnav.directions import DX, DY
from gridnav.world import PAIR_CANDIDATES

SQ2 = math.sqrt(2.0)
MOVES = [(int(DX[i]), int(DY[i]), SQ2 if DX[i] and DY[i] else 1.0) for i in range(8)]


def py_legal(occ, size, x, y, i, rule):
    dx, dy, _ = MOVES[i]
    nx, ny = x + dx, y + dy
    if not (0 <= nx < size and 0 <= ny < size) or occ[ny][nx]:
        return False
    return not (rule == 1 and dx and dy and (occ[y][nx] or occ[ny][x]))


def py_search(occ, size, s, goal, rule):
    """Reverse A* with gridnav's documented tie-breaking, run to completion (f <= cost)."""
    sx, sy = s
    g = {goal: 0.0}
    parent = {goal: None}
    closed = set()
    heap = [(math.hypot(goal[0] - sx, goal[1] - sy), -0.0, 0, goal)]
    pushes, best = 1, math.inf
    while heap:
        f, _, _, u = heapq.heappop(heap)
        if f > best + 1e-9:
            break
        if u in closed:
            continue
        closed.add(u)
        if u == s:
            best = g[u]
        for i in range(8):
            if not py_legal(occ, size, u[0], u[1], i, rule):
                continue
            v = (u[0] + MOVES[i][0], u[1] + MOVES[i][1])
            if v in closed:
                continue
            ng = g[u] + MOVES[i][2]
            if ng < g.get(v, math.inf):
                g[v], parent[v] = ng, u
                heapq.heappush(heap, (ng + math.hypot(sx - v[0], sy - v[1]), -ng, pushes, v))
                pushes += 1
    return best, g, parent, closed


def py_run(config: DatasetConfig, r: int):
    w = config.world
    size, rule = w.size, 0 if w.diagonal == "free" else 1
    rng = run_rng(config.seed, r)
    for _ in range(w.max_attempts):
        u = rng.random(w.block_size)
        k = 0
        occ = [[False] * size for _ in range(size)]
        for y in range(size):
            for x in range(size):
                occ[y][x] = u[k] < w.obstacle_prob
                k += 1
        for _ in range(w.wall_count):
            length = w.wall_min_len + int(u[k + 1] * (w.wall_max_len - w.wall_min_len + 1))
            along, across = int(u[k + 2] * (size - length + 1)), int(u[k + 3] * size)
            for j in range(length):
                if u[k] < 0.5:
                    occ[across][along + j] = True
                else:
                    occ[along + j][across] = True
            k += 4
        for _ in range(PAIR_CANDIDATES):
            sx, sy, gx, gy = (int(u[k + j] * size) for j in range(4))
            k += 4
            if occ[sy][sx] or occ[gy][gx] or (sx, sy) == (gx, gy):
                continue
            if (sx - gx) ** 2 + (sy - gy) ** 2 < w.min_start_goal_distance ** 2 - 1e-9:
                continue
            cost, g, parent, closed = py_search(occ, size, (sx, sy), (gx, gy), rule)
            if cost < math.inf:
                return py_rows(occ, size, rule, (sx, sy), (gx, gy), g, parent, closed, r)
    raise RuntimeError("generation failed")


def py_rows(occ, size, rule, s, goal, g, parent, closed, r):
    path = [s]
    while parent[path[-1]] is not None:
        path.append(parent[path[-1]])
    rows = []
    for (x, y), nxt in zip(path, path[1:]):
        sensors = []
        for dx, dy, _ in MOVES:
            n, cx, cy = 0, x + dx, y + dy
            while 0 <= cx < size and 0 <= cy < size and not occ[cy][cx]:
                n, cx, cy = n + 1, cx + dx, cy + dy
            sensors.append(n)
        mask, action = 0, -1
        for i in range(8):
            if py_legal(occ, size, x, y, i, rule):
                t = (x + MOVES[i][0], y + MOVES[i][1])
                if t in closed and abs(g[t] + MOVES[i][2] - g[(x, y)]) <= 1e-9:
                    mask |= 1 << i
                if t == nxt:
                    action = i
        rows.append((r, x, y, *sensors, action, mask))
    return rows


def timed(fn, repeat=3, clock=time.perf_counter):
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        out = fn()
        best = min(best, clock() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference-runs", type=int, default=300, help="runs timed with the Python reference")
    ap.add_argument("--big-runs", type=int, default=1_000_000, help="runs streamed to Parquet (0 skips)")
    args = ap.parse_args()

    base = PRESETS["paper-10k"]
    print(f"load average (1, 5, 15 min) at start: {os.getloadavg()}")
    frames = {}
    for expert in ("paper", "bearing", "astar-goal"):
        cfg = replace(base, expert=expert)
        generate_dataset(replace(cfg, runs=50))  # warm: numba cache loaded, first-call dispatch done
        cpu, df = timed(lambda: generate_dataset(cfg), clock=time.process_time)
        t2, df2 = timed(lambda: generate_dataset(replace(cfg, workers=2)))
        assert df.equals(df2), f"workers=2 changed the {expert} table"
        frames[expert] = df
        print(f"paper-10k, expert {expert:<10}: {cpu / cfg.runs * 1e6:6.1f} us/run CPU, 1 worker "
              f"({len(df) / cpu:10,.0f} rows/s); 2 workers {t2:.3f} s wall, pool start included, same table")
    legacy = replace(base, expert="astar-goal")
    t1, df = timed(lambda: generate_dataset(legacy))
    n_ref = args.reference_runs
    t_ref, ref = timed(lambda: [row for r in range(n_ref) for row in py_run(legacy, r)], repeat=1)
    sub = df[df.run_id < n_ref]
    cols = ["run_id", "position_x", "position_y", *[f"sensor_{i}" for i in range(8)], "action", "optimal_actions"]
    assert np.array_equal(sub[cols].to_numpy(np.int64), np.array(ref, dtype=np.int64)), "reference disagrees"

    per_run, per_run_ref = t1 / legacy.runs, t_ref / n_ref
    print(f"astar-goal, 1 worker: {t1:.3f} s wall  {per_run * 1e6:6.1f} us/run  ({len(df)} rows)")
    print(f"Python reference    : {per_run_ref * 1e6:6.1f} us/run wall on {n_ref} runs (identical rows)")
    print(f"speed-up vs reference: {per_run_ref / per_run:.0f}x")
    print(f"load average at end: {os.getloadavg()}")

    if args.big_runs:
        big = replace(base, runs=args.big_runs, workers=2)  # the paper expert
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "big.parquet")
            t0 = time.perf_counter()
            _, rows = write_dataset(big, out)
            dt = time.perf_counter() - t0
            size = os.path.getsize(out) / 2**20
        parent = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
        child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**10
        print(f"{big.runs:,} runs -> Parquet, 2 workers: {dt:.1f} s, {rows:,} rows ({rows / dt:,.0f} rows/s), "
              f"{size:.0f} MiB file; peak RSS: parent {parent:.0f} MiB, largest worker {child:.0f} MiB, "
              f"bound for all three {parent + 2 * child:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
