"""Peak memory of the streaming commands: ``generate`` of 10^7 runs (2 workers) and ``record``
of 10^4 episodes, each run as a real ``gridnav`` process.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_memory.py [--runs 10000000] [--episodes 10000]
        [--only generate|record]

Prints, per command: wall time, output size, the peak of the summed resident memory of the
process and all its children, RSS and PSS (sampled every 0.1 s with psutil, if installed) and the largest
single process's peak (``getrusage``: RUSAGE_CHILDREN's ru_maxrss is the largest descendant's,
not a sum). The target is under 1 GB (summed). A recording of more than
``viz.record.FOOTER_EPISODES`` episodes is streamed without Rerun's footer, whose manifest the
file sink would hold in memory (10^4 episodes: 398 MiB peak without it, 2.5 GiB with it).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LIMIT = 2**30


def _tree_memory(proc) -> tuple[int, int]:
    """(summed RSS, summed PSS) of ``proc`` and its descendants. RSS counts the pages a forked
    worker shares with its parent once per process; PSS splits them between the sharers."""
    rss = pss = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            info = p.memory_full_info()
        except Exception:  # exited between listing and reading
            continue
        rss += info.rss
        pss += getattr(info, "pss", info.rss)
    return rss, pss


def measure(argv: list[str]) -> dict:
    """Run ``gridnav argv``; its wall time and peak memory (bytes)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    peak_sum = peak_pss = 0
    if psutil is not None:
        proc = psutil.Process(p.pid)
        while p.poll() is None:
            try:
                rss, pss = _tree_memory(proc)
            except psutil.NoSuchProcess:
                break
            peak_sum, peak_pss = max(peak_sum, rss), max(peak_pss, pss)
            time.sleep(0.1)
    out, err = p.communicate()
    if p.returncode != 0:
        sys.exit(f"gridnav {' '.join(argv)} failed ({p.returncode}): {err}")
    largest = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # KiB on Linux
    return {"seconds": time.perf_counter() - t0, "peak_sum": peak_sum or None, "peak_pss": peak_pss,
            "largest": largest,
            "stdout": out.strip().splitlines()[-1] if out.strip() else ""}


def report(name: str, m: dict, files) -> None:
    size = sum(f.stat().st_size for f in files)
    summed = (f"{m['peak_sum'] / 2**20:.0f} MiB (PSS {m['peak_pss'] / 2**20:.0f} MiB)" if m["peak_sum"]
              else "n/a (no psutil)")
    ok = "OK" if (m["peak_sum"] or m["largest"]) < LIMIT else "OVER 1 GiB"
    print(f"{name}: {m['seconds']:.1f} s, {size / 1e6:.1f} MB written; peak RSS parent + children {summed}, "
          f"largest process {m['largest'] / 2**20:.0f} MiB [{ok}]")
    print(f"  ({m['stdout']})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000_000)
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--only", choices=("generate", "record"))
    args = ap.parse_args()
    os.environ.setdefault("PYTHONPATH", str(Path(__file__).resolve().parents[1]))
    with tempfile.TemporaryDirectory() as tmp:
        if args.only in (None, "generate"):
            out = Path(tmp) / "big.parquet"
            m = measure(["generate", "--runs", str(args.runs), "--workers", "2", "--out", str(out)])
            report(f"generate --runs {args.runs} --workers 2", m, [out])
            out.unlink()
        if args.only in (None, "record"):
            out = Path(tmp) / "many.rrd"
            m = measure(["record", "--episodes", str(args.episodes), "--out", str(out)])
            report(f"record --episodes {args.episodes}", m, [out])


if __name__ == "__main__":
    main()
