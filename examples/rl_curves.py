"""The learning curves of several `gridnav rl` runs (seeds of one setting) in one plot: each
run's running success over its last 100 training episodes against training env steps, read from
the `curve.json` every policy folder holds.

    .venv/bin/python examples/rl_curves.py runs/ppo-s0 runs/ppo-s1 runs/ppo-s2 --out curves.png
    .venv/bin/python examples/rl_curves.py --out curves.png   # trains 2 tiny PPO runs first (seconds)
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from gridnav.plots import new_figure, save_png

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("runs", nargs="*", type=Path, help="policy folders of `gridnav rl` (none: train two tiny runs)")
ap.add_argument("--out", type=Path, required=True, help="the PNG")
ap.add_argument("--title", default="")
args = ap.parse_args()

with tempfile.TemporaryDirectory() as tmp:
    runs = args.runs
    if not runs:  # the suite's mode: two seeds of a tiny PPO run
        from gridnav.app.cli import main

        runs = [Path(tmp) / f"s{s}" for s in range(2)]
        for s, r in enumerate(runs):
            assert main(["rl", "--steps", "2048", "--seed", str(s), "--out", str(r)]) == 0
    fig = new_figure(7, 4, dpi=110)
    ax = fig.subplots()
    finals = []
    for r in runs:
        c = json.loads((r / "curve.json").read_text())
        t, s = np.asarray(c["timesteps"]), np.asarray(c["success_100"])
        ax.plot(t, s, lw=1.2, label=f"{r.name} (last {s[-1]:.3f})" if len(s) else r.name)
        finals.append(float(s[-1]) if len(s) else float("nan"))
    ax.set_xlabel("training env steps")
    ax.set_ylabel("success, last 100 training episodes")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if args.title:
        ax.set_title(args.title, fontsize=10)
    save_png(fig, args.out)
print(f"{len(runs)} curves -> {args.out}; final running success: {', '.join(f'{f:.3f}' for f in finals)}")
