"""Peak memory and speed of ``gridnav evaluate --map``, each run as a real ``gridnav`` process:

(a) a random 2,048 x 2,048 map (20% blocked, written as a MovingAI .map) with 5,000 scenarios
    (a .scen whose lengths are the expert's: starts drawn on the map around 50 goals, the
    length of each the goal's distance field at its start), ``--scen``;
(b) the largest real map under tests/data/ that has a scenario file, with its scenarios;
(c) a random 1,024 x 1,024 map with 1,000 drawn worlds (``--worlds``).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_map_eval.py [--side 2048] [--scenarios 5000]
        [--drawn-side 1024] [--worlds 1000] [--only a|b|c]

Prints, per command: the peak of the summed resident memory of the process and its children
(RSS and PSS, sampled every 0.1 s with psutil, as benchmarks/bench_memory.py), the wall time
of the command and of its episodes (the JSON's ``wall_seconds``), episodes a second, the worlds
stepped together (``chunk_worlds``) and whether the peak is under the 1.5 GiB target.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_memory import measure  # noqa: E402  (benchmarks/ is the script's folder)

ROOT = Path(__file__).resolve().parents[1]
TARGET = 1.5 * 2**30
"""Peak RSS (bytes, summed over the process and its children) each command must stay under:
1.5 GB counted as benchmarks/bench_memory.py counts 1 GB (2^30 bytes)."""


def write_random_map(path: Path, side: int, blocked: float = 0.2, seed: int = 0) -> None:
    """A ``side`` x ``side`` MovingAI map with each cell blocked (``@``) with probability ``blocked``."""
    occ = np.random.default_rng(seed).random((side, side)) < blocked
    rows = np.where(occ, ord("@"), ord(".")).astype(np.uint8)
    body = b"\n".join(r.tobytes() for r in rows)
    path.write_bytes(f"type octile\nheight {side}\nwidth {side}\nmap\n".encode() + body + b"\n")


def write_scenarios(map_path: Path, path: Path, n: int, goals: int = 50, seed: int = 0) -> None:
    """``n`` scenarios on ``map_path`` (no-corner-cut lengths from the expert's distance field):
    ``goals`` goals drawn by gridnav.maps.MapSampler, then for each its share of starts among the
    cells that reach it at least a quarter of the side away, uniformly."""
    from gridnav.expert import distance_field
    from gridnav.maps import MapSampler, load_map

    gmap = load_map(map_path)
    h, w = gmap.height, gmap.width
    rng = np.random.default_rng(seed)
    sampler = MapSampler(gmap, "no-corner-cut")
    lines = ["version 1"]
    for k in range(goals):
        count = n // goals + (k < n % goals)
        if not count:
            continue
        _, (gx, gy) = sampler.draw(rng)
        dist = distance_field(gmap.occupancy, (gx, gy), "no-corner-cut")
        ys, xs = np.nonzero(np.isfinite(dist) & (np.hypot(*np.meshgrid(np.arange(w) - gx, np.arange(h) - gy))
                                                 >= min(h, w) / 4))
        for j in rng.choice(len(xs), size=count, replace=len(xs) < count):
            sx, sy = int(xs[j]), int(ys[j])
            lines.append(f"{k % 10}\t{map_path.name}\t{w}\t{h}\t{sx}\t{h - 1 - sy}\t{gx}\t{h - 1 - gy}\t"
                         f"{dist[sy, sx]:.8f}")
    path.write_text("\n".join(lines) + "\n")


def largest_real_map() -> tuple[Path, Path]:
    """The biggest .map under tests/data/ (by cells) with a .scen naming it."""
    best = None
    for scen in sorted((ROOT / "tests" / "data").rglob("*.scen")):
        name = scen.read_text().splitlines()[1].split("\t")[1]
        m = scen.parent / Path(name).name
        if m.is_file():
            head = dict(line.split(" ", 1) for line in m.read_text().splitlines()[1:3])
            cells = int(head["height"]) * int(head["width"])
            if best is None or cells > best[0]:
                best = (cells, m, scen)
    if best is None:
        sys.exit("no .map with its .scen under tests/data/")
    return best[1], best[2]


def run(name: str, argv: list[str], out: Path) -> None:
    """Run ``gridnav evaluate argv --json out`` and print its figures."""
    m = measure(["evaluate", *argv, "--json", str(out)])
    record = json.loads(out.read_text())
    n, episodes_s = record["episodes"], record["wall_seconds"]
    peak = m["peak_sum"]
    verdict = "n/a (no psutil)" if peak is None else ("OK" if peak <= TARGET else "OVER 1.5 GiB")
    peak_text = "n/a" if peak is None else f"{peak / 2**20:.0f} MiB (PSS {m['peak_pss'] / 2**20:.0f} MiB)"
    print(f"{name}: peak RSS parent + children {peak_text} [{verdict}]; {m['seconds']:.1f} s wall, "
          f"{episodes_s:.1f} s of episodes, {n / episodes_s:.2f} episodes/s, {record['chunk_worlds']} at a time; "
          f"success {record['success_rate']:.3f}"
          + (f", reference mismatches {record['reference_mismatches']}" if "reference_mismatches" in record else ""),
          flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="(a) --side/--scenarios, (b) the real map, (c) --drawn-side/--worlds")
    ap.add_argument("--side", type=int, default=2048, help="(a) the random map's side (default 2048)")
    ap.add_argument("--scenarios", type=int, default=5000, help="(a) scenarios on it (default 5000)")
    ap.add_argument("--drawn-side", type=int, default=1024, help="(c) the random map's side (default 1024)")
    ap.add_argument("--worlds", type=int, default=1000, help="(c) worlds drawn on it (default 1000)")
    ap.add_argument("--only", choices=("a", "b", "c"), help="run one of the three")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "a"):
            m, s = tmp / f"random-{args.side}.map", tmp / f"random-{args.side}.map.scen"
            t0 = time.perf_counter()
            write_random_map(m, args.side)
            write_scenarios(m, s, args.scenarios)
            print(f"(a) map and {args.scenarios} scenarios written in {time.perf_counter() - t0:.1f} s", flush=True)
            run(f"(a) evaluate --policy expert --map {m.name} ({args.side} x {args.side}) --scen "
                f"({args.scenarios} scenarios)", ["--policy", "expert", "--map", str(m), "--scen", str(s)],
                tmp / "a.json")
            m.unlink()
            s.unlink()
        if args.only in (None, "b"):
            m, s = largest_real_map()
            run(f"(b) evaluate --policy expert --map {m.relative_to(ROOT)} --scen {s.name}",
                ["--policy", "expert", "--map", str(m), "--scen", str(s)], tmp / "b.json")
        if args.only in (None, "c"):
            m = tmp / f"random-{args.drawn_side}.map"
            write_random_map(m, args.drawn_side, seed=1)
            run(f"(c) evaluate --policy expert --map {m.name} ({args.drawn_side} x {args.drawn_side}) "
                f"--worlds {args.worlds}", ["--policy", "expert", "--map", str(m), "--worlds", str(args.worlds)],
                tmp / "c.json")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)


if __name__ == "__main__":
    main()
