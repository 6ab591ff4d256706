"""The expert on a large map: gridnav's A* and distance field over scenarios of a 512 x 512
map, against a plain-Python A* (heapq, the same moves, costs and no-corner-cut rule) in the
same run, which must find the same lengths.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_maps.py [--size 512] [--scenarios 100] [--python 10]

The map: random obstacles (probability 0.25, seed 0) with the scenarios' start and goal pairs
drawn on free, connected cells at least a quarter of the side apart (as a MovingAI
random-obstacle map's buckets). CPU time (``time.process_time``), numba compiled before timing.
"""

from __future__ import annotations

import argparse
import heapq
import math
import time

import numpy as np

from gridnav.directions import DX, DY, STEP_LENGTH
from gridnav.expert import astar_with_cost, distance_field


def python_astar(occupancy: np.ndarray, start, goal) -> float:
    """Octile A* in plain Python (lists, heapq): the cost of an optimal no-corner-cut path (inf:
    none). The baseline re-states the move rule of ``gridnav.expert.legal`` on purpose."""
    occ = occupancy.tolist()
    h, w = occupancy.shape
    gx, gy = goal
    moves = [(int(DX[i]), int(DY[i]), float(STEP_LENGTH[i])) for i in range(8)]
    best = {start: 0.0}
    heap = [(0.0, 0.0, start)]
    done = set()
    while heap:
        _, g, (x, y) = heapq.heappop(heap)
        if (x, y) == goal:
            return g
        if (x, y) in done:
            continue
        done.add((x, y))
        for dx, dy, step in moves:
            nx, ny = x + dx, y + dy
            if not (0 <= nx < w and 0 <= ny < h) or occ[ny][nx] or (dx and dy and (occ[y][nx] or occ[ny][x])):
                continue
            ng = g + step
            if ng < best.get((nx, ny), math.inf):
                best[(nx, ny)] = ng
                dx, dy = abs(gx - nx), abs(gy - ny)
                heapq.heappush(heap, (ng + max(dx, dy) + (math.sqrt(2) - 1) * min(dx, dy), ng, (nx, ny)))
    return math.inf


def scenarios(occ: np.ndarray, count: int, rng) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """``count`` (start, goal) pairs of free cells, connected, at least a quarter side apart."""
    h, w = occ.shape
    out = []
    while len(out) < count:
        ys, xs = np.nonzero(~occ)
        i, j = rng.integers(len(xs), size=2)
        s, g = (int(xs[i]), int(ys[i])), (int(xs[j]), int(ys[j]))
        if math.dist(s, g) >= w / 4 and np.isfinite(distance_field(occ, g, "no-corner-cut")[s[1], s[0]]):
            out.append((s, g))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--python", type=int, default=10, help="scenarios also searched by the plain-Python A*")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    occ = rng.random((args.size, args.size)) < 0.25
    pairs = scenarios(occ, args.scenarios, rng)
    astar_with_cost(occ, pairs[0][0], pairs[0][1], "no-corner-cut")  # compile
    distance_field(occ, pairs[0][1], "no-corner-cut")
    t0 = time.process_time()
    costs = [astar_with_cost(occ, s, g, "no-corner-cut")[1] for s, g in pairs]
    t_astar = time.process_time() - t0
    t0 = time.process_time()
    for _, g in pairs:
        distance_field(occ, g, "no-corner-cut")
    t_field = time.process_time() - t0
    k = min(args.python, len(pairs))
    t0 = time.process_time()
    py = [python_astar(occ, s, g) for s, g in pairs[:k]]
    t_py = time.process_time() - t0
    assert all(abs(a - b) < 1e-9 for a, b in zip(costs, py)), "the two A* disagree"
    print(f"{args.size} x {args.size} map, obstacle probability 0.25, {len(pairs)} scenarios, "
          f"mean optimal length {np.mean(costs):.1f}, CPU time")
    print(f"  gridnav A*               {t_astar:8.3f} s  {1e3 * t_astar / len(pairs):8.2f} ms per search")
    print(f"  gridnav distance field   {t_field:8.3f} s  {1e3 * t_field / len(pairs):8.2f} ms per field")
    print(f"  plain-Python A* ({k:>3})    {t_py:8.3f} s  {1e3 * t_py / k:8.2f} ms per search"
          f"  ->  gridnav's A* {t_py / k / (t_astar / len(pairs)):.0f}x faster, same lengths")


if __name__ == "__main__":
    main()
