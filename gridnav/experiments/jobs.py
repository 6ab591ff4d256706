"""Running the reproduction's training jobs: cached datasets, one fit-and-score per job, worker
processes, and the record of a run (machine, load, seconds).

Jobs run in ``workers`` spawned processes, each model single-threaded (one process per core
uses the cores better than threads inside one model: libsvm and the small torch MLPs are serial,
and every fit is deterministic, so the results do not depend on ``workers``).
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from ..models import default_n_jobs
from ..parallel import local_or

ProgressFn = Callable[[int, int, str], None]
"""``progress(done, total, message)``, called after each finished job."""


def cached_dataset(preset_name: str, data_dir="data", runs: int | None = None):
    """The preset's dataset from ``data_dir/<preset>.parquet``, generated (and saved atomically)
    when missing or generated with another config. ``runs`` shrinks the preset (smoke tests;
    cached as ``<preset>-<runs>runs.parquet``). Returns (DataFrame, path)."""
    from dataclasses import replace

    from ..dataset import dataset_config, generate_dataset, load_dataset, preset, save_dataset
    from ..errors import DatasetError

    config = preset(preset_name)
    name = preset_name
    if runs is not None:
        config = replace(config, runs=runs)
        name = f"{preset_name}-{runs}runs"
    path = Path(data_dir) / f"{name}.parquet"
    if path.is_file():
        try:
            df = load_dataset(path)
            cached = dataset_config(df)
        except DatasetError:
            cached = None
        if cached is not None and cached.to_dict() | {"workers": 1} == config.to_dict() | {"workers": 1}:
            # the expert is part of the config: a file of another expert is regenerated
            return df, path
    df = generate_dataset(config)
    save_dataset(df, path)
    return df, path


def tie_statistics(table) -> dict:
    """How often A*'s label is one of several optimal moves."""
    mask = np.asarray(table["optimal_actions"], dtype=np.int64)
    n_opt = sum(((mask >> i) & 1) for i in range(8))
    return {"rows": int(len(mask)), "runs": int(np.unique(np.asarray(table["run_id"])).size),
            "share_rows_with_ties": float(np.mean(n_opt > 1)), "mean_optimal_moves": float(np.mean(n_opt))}


# -- jobs -------------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def _load(path: str):
    from ..dataset import load_dataset

    return load_dataset(path)


@lru_cache(maxsize=8)
def _split(path: str, split: str, seed: int):
    from .training import split_indices

    return split_indices(_load(path), split, 0.2, seed)


def _run_job(job: dict) -> dict:
    """One fit and score; ``job`` is a plain dict so it crosses process boundaries. Its keys:
    model, features, split, seed, data, optionally params, scale, labels ("goal-closest":
    relabelled by goal bearing), split_seed, and protocol ("paper": the mlp is the paper's
    scikit-learn MLP, :func:`gridnav.experiments.training.paper_mlp`, with ``params``
    hidden_layers and max_iter)."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from contextlib import nullcontext

    from .training import TrainConfig, flush_denormals, paper_mlp, train_and_score

    table = _load(job["data"])
    params = job.get("params", {})
    model, numerics = None, nullcontext()
    if job.get("protocol") == "paper" and job["model"] == "mlp":
        model = paper_mlp(params.get("hidden_layers", (100, 50)), job["seed"], params.get("max_iter", 500))
        params, numerics = {}, flush_denormals()
    config = TrainConfig(model=job["model"], features=job["features"], split=job["split"], seed=job["seed"],
                         params=params, scale=job.get("scale"))
    labels = job.get("labels")
    if labels == "goal-closest":
        from .training import goal_closest_labels

        table = table.copy()
        table["action"] = goal_closest_labels(table).astype(table["action"].dtype)
    with warnings.catch_warnings(), numerics:  # the paper's MLP may stop at max_iter: that is its protocol
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = train_and_score(table, config, n_jobs=job.get("n_jobs", 1), model=model,
                                 split=_split(job["data"], job["split"], job.get("split_seed", job["seed"])))
    out = {k: job[k] for k in ("id", "model", "features", "split", "seed")}
    out.update({k: job[k] for k in ("column", "dataset", "params", "labels", "scale", "protocol", "variant") if k in job})
    s = result.summary()
    out.update({k: s[k] for k in ("accuracy", "optimal_move_accuracy", "fit_seconds", "predict_seconds",
                                  "fit_cpu_seconds", "predict_cpu_seconds",
                                  "n_train", "n_test", "n_train_runs", "n_test_runs", "per_class",
                                  "confusion_matrix")})
    est = getattr(result.model, "steps", [[None, result.model]])[-1][1]
    if hasattr(est, "n_epochs_"):
        out["epochs"] = int(est.n_epochs_)
        out["best_epoch"] = int(est.best_epoch_)
    elif hasattr(est, "n_iter_") and job["model"] == "mlp":  # scikit-learn's MLP keeps its last epoch
        out["epochs"] = out["best_epoch"] = int(est.n_iter_)
    return out


def _run_job_alone(job: dict) -> dict:
    """:func:`_run_job` single-threaded wherever an executor runs it (here, a local worker, a
    Ray task): BLAS and OpenMP pools and torch at one thread while it runs, put back after."""
    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")  # a torch model sets its own threads (MLPClassifier.num_threads)
    threads = torch.get_num_threads() if torch is not None else None
    try:
        with threadpool_limits(1):
            if torch is not None:
                torch.set_num_threads(1)
            return _run_job(job)
    finally:
        if threads is not None:
            torch.set_num_threads(threads)


def run_jobs(jobs: list[dict], workers: int | None = None, progress: ProgressFn | None = None,
             executor=None) -> list[dict]:
    """Run ``jobs`` (dicts for :func:`_run_job`), each single-threaded, in ``workers`` spawned
    processes (:class:`~gridnav.parallel.processes.ProcessPool`; 1: here), or on ``executor``
    (:mod:`gridnav.parallel`, e.g. Ray; ``workers`` is then ignored, and the datasets' paths must
    be readable where the tasks run); results in job order whatever the completion order."""
    workers = default_n_jobs() if workers is None else workers
    if workers < 1:
        raise ConfigError("workers", workers, "an integer >= 1")
    done, out = 0, {}

    def record(res):
        nonlocal done
        done += 1
        out[res["id"]] = res
        if progress is not None:
            tag = f"{res['model']} {res.get('column', res['features'])} {res['split']}"
            if res.get("params", {}).get("hidden_layers"):
                tag += " " + str(list(res["params"]["hidden_layers"]))
            progress(done, len(jobs), f"{tag}: accuracy {res['accuracy']:.3f}, any-optimal "
                                      f"{res['optimal_move_accuracy']:.3f} (fit {res['fit_seconds']:.1f} s)")

    # one job per task, single-threaded; spawned local workers (the models' OpenMP and torch
    # threads must not be forked), unordered with one job each at a time, so the longest jobs
    # (sorted first by the callers) never wait; the data paths resolved for any worker's cwd
    with local_or(executor, min(workers, len(jobs)), ahead=1, start="spawn") as ex:
        results = ex.imap(_run_job_alone, [{**j, "n_jobs": 1, "data": str(Path(j["data"]).resolve())} for j in jobs],
                          ordered=False)
        try:
            for res in results:
                record(res)
        finally:
            results.close()  # stopped early: cancels the jobs in flight
    return [out[j["id"]] for j in jobs]



def run_entry(what: str, results: list[dict], wall: float, workers: int, load0) -> dict:
    """One entry of a result's run log: jobs, wall and CPU seconds, workers, load at start and end."""
    cpu = sum(r.get("fit_cpu_seconds", 0.0) + r.get("predict_cpu_seconds", 0.0) for r in results)
    return {"what": what, "jobs": len(results), "wall_seconds": round(wall, 1), "cpu_seconds": round(cpu, 1),
            "workers": workers, "cpus": default_n_jobs(), "load_average_at_start": load0,
            "load_average_at_end": machine_info()["load_average_1_5_15"]}



def machine_info() -> dict:
    """CPUs, platform, Python version and the 1/5/15-minute load average of this machine."""
    import platform

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"cpus": default_n_jobs(), "platform": platform.platform(), "python": platform.python_version(),
            "load_average_1_5_15": [round(v, 2) for v in load]}

