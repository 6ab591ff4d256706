"""The paper's A* expert: time per path on the worlds of a dataset preset, beside gridnav's
current expert on the same worlds, one core.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_paper_expert.py [--preset paper-10k]

Prints microseconds per path (best of --repeat; wall clock, and process CPU time, which a
loaded machine inflates less) for the numba kernels called in a numba loop with reused scratch
(what a dataset kernel pays) and for the Python entry points (`paper_astar`, `gridnav.expert.astar`,
which allocate their workspace per call).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from numba import njit

from gridnav.dataset import preset, rebuild_world
from gridnav.directions import rule_code
from gridnav.expert import Workspace, astar, search_kernel, trace_path
from gridnav.paper_expert import PaperWorkspace, paper_astar, paper_search

from bench_dataset import timed  # the benchmarks' one best-of timer (this folder is on sys.path)


@njit(cache=True)
def _paper_all(occs, ends, rule, cell_g, cell_e, ent, hkey, hidx,
               path_x, path_y):
    total = 0
    for k in range(occs.shape[0]):
        total += paper_search(occs[k], ends[k, 0], ends[k, 1], ends[k, 2], ends[k, 3], rule,
                              cell_g, cell_e, ent, hkey, hidx,
                              path_x, path_y)
    return total


@njit(cache=True)
def _gridnav_all(occs, ends, rule, g, parent, closed, kf, kg, ks, knode, heap, path_x, path_y):
    total = 0
    w = occs.shape[2]
    for k in range(occs.shape[0]):
        search_kernel(occs[k], ends[k, 0], ends[k, 1], ends[k, 2], ends[k, 3], rule, False,
                      g, parent, closed, kf, kg, ks, knode, heap)
        total += trace_path(parent, ends[k, 1] * w + ends[k, 0], w, path_x, path_y)
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper-10k")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    cfg = preset(args.preset)
    worlds = [rebuild_world(cfg, r) for r in range(cfg.runs)]
    occs = np.stack([w.occupancy for w in worlds]).astype(np.bool_)
    ends = np.array([(*w.start, *w.goal) for w in worlds], dtype=np.int64)
    rule = rule_code(cfg.world.diagonal)
    ncell = occs.shape[1] * occs.shape[2]
    pw, gw = PaperWorkspace(occs.shape[1], occs.shape[2]), Workspace(ncell)
    px, py = np.empty(ncell, np.int64), np.empty(ncell, np.int64)

    paper = lambda: _paper_all(occs, ends, rule, *pw.arrays())  # noqa: E731
    current = lambda: _gridnav_all(occs, ends, rule, *gw.arrays(), px, py)  # noqa: E731
    paper(), current()  # compile / load the cache
    t_paper, cells_paper = timed(paper, args.repeat)
    t_cur, cells_cur = timed(current, args.repeat)
    c_paper, _ = timed(paper, args.repeat, time.process_time)
    c_cur, _ = timed(current, args.repeat, time.process_time)
    n = len(worlds)
    t_pp, _ = timed(lambda: [paper_astar(w.occupancy, w.start, w.goal) for w in worlds], 1)
    t_pc, _ = timed(lambda: [astar(w.occupancy, w.start, w.goal) for w in worlds], 1)

    print(f"{args.preset}: {n} worlds {occs.shape[2]}x{occs.shape[1]}, diagonal={cfg.world.diagonal}, "
          f"{cells_paper / n:.2f} cells per paper path, {cells_cur / n:.2f} per current path")
    print(f"numba loop, reused scratch : paper expert {t_paper / n * 1e6:6.2f} us/path   "
          f"current expert (search_kernel + trace_path) {t_cur / n * 1e6:6.2f} us/path")
    print(f"  same, CPU time (load-proof): paper expert {c_paper / n * 1e6:6.2f} us/path   "
          f"current expert {c_cur / n * 1e6:6.2f} us/path")
    print(f"Python entry points        : paper_astar  {t_pp / n * 1e6:6.2f} us/path   "
          f"gridnav.expert.astar {t_pc / n * 1e6:6.2f} us/path")
    return 0


if __name__ == "__main__":
    sys.exit(main())
