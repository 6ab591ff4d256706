"""Train a classifier on expert rollouts, score it two ways, save it safely and load it back.

    python examples/train_and_score.py                 # 500 runs, random forest, a few seconds
    python examples/train_and_score.py --runs 80 --model nb --out /tmp/demo
    GRIDNAV_EXAMPLE_RUNS=100 python examples/train_and_score.py

The row split is the paper's protocol (steps of one world land on both sides); the world split
keeps every run on one side. Strict accuracy counts the move A* chose; any-optimal accuracy counts
every optimal move at the cell.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from gridnav import DatasetConfig, generate_dataset
from gridnav.directions import NAMES
from gridnav.experiments.training import TrainConfig, train_and_score
from gridnav.features import feature_matrix
from gridnav.models import load_model, save_model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=int(os.environ.get("GRIDNAV_EXAMPLE_RUNS", 500)))
    p.add_argument("--model", default=os.environ.get("GRIDNAV_EXAMPLE_MODEL", "rf"))
    p.add_argument("--features", default="dist+dir")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--out", type=Path, default=None, help="where to save the model (default: a temp folder)")
    args = p.parse_args()

    df = generate_dataset(DatasetConfig(runs=args.runs, seed=args.seed))
    print(f"{args.runs} worlds -> {len(df):,} labelled steps")
    results = {}
    for split in ("row", "world"):
        r = train_and_score(df, TrainConfig(model=args.model, features=args.features, split=split, seed=args.seed))
        results[split] = r
        print(f"{args.model} on {args.features}, {split} split: accuracy {r.accuracy:.3f}, any-optimal "
              f"{r.optimal_move_accuracy:.3f} ({r.n_train:,} train / {r.n_test:,} test rows, fit {r.fit_seconds:.2f} s)")
    recall = results["world"].metrics["per_class"]
    print("world-split recall by move: " + ", ".join(f"{n} {recall[n]['recall']:.2f}" for n in NAMES))

    out = args.out or Path(tempfile.mkdtemp(prefix="gridnav-example-"))
    path = save_model(results["world"].model, out / f"{args.model}-{args.features}", args.features,
                      train_config=results["world"].config.to_dict())
    loaded = load_model(path)
    X = feature_matrix(df, loaded.feature_set)
    same = bool(np.array_equal(loaded.predict(X), results["world"].model.predict(X)))
    print(f"saved to {path} ({', '.join(sorted(f.name for f in path.iterdir()))}); "
          f"reloaded model predicts identically: {same}")


if __name__ == "__main__":
    main()
