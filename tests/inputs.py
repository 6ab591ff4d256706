"""Valid input files for the bad-input and fuzz tests: a dataset (Parquet and CSV) and two
saved models (nb and mlp, dist+dir) trained on it."""

import numpy as np

from gridnav import generate_dataset, save_dataset
from gridnav.features import feature_matrix
from gridnav.models import make_model, save_model


def write_inputs(root, config):
    """Write d.parquet, d.csv, nb/ and mlp/ under ``root`` from ``config``'s dataset; returns it."""
    df = generate_dataset(config)
    save_dataset(df, root / "d.parquet")
    save_dataset(df, root / "d.csv")
    X, y = feature_matrix(df, "dist+dir"), np.asarray(df["action"])
    save_model(make_model("nb").fit(X, y), root / "nb", "dist+dir")
    save_model(make_model("mlp", max_epochs=2).fit(X, y), root / "mlp", "dist+dir")
    return df
