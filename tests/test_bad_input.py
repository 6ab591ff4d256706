"""Bad input at every boundary of every command: malformed and out-of-range data files, edited
metadata and manifests, aliased and special output paths, huge and negative numbers.

Each case runs the CLI in-process (``gridnav.app.cli.main``) and asserts: exit status 2, exactly
one line on stderr that names the problem, no traceback, every input unchanged (hashed before
and after) and nothing left at the output path.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from gridnav.app.cli import main
from gridnav.dataset import COLUMN_RULES, DTYPES, DatasetConfig, load_dataset, save_dataset
from gridnav.errors import DatasetError, ModelFileError, OutputPathError
from gridnav.files import check_out_path
from gridnav.models import load_model
from gridnav.models.persist import MANIFEST, _canonical
from gridnav.world import WorldConfig
from inputs import write_inputs

SIZE = 12
CONFIG = DatasetConfig(runs=30, world=WorldConfig(size=SIZE, min_start_goal_distance=5.0), seed=3)


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """A small valid dataset (Parquet and CSV) and a saved model (nb and mlp), read-only inputs."""
    root = tmp_path_factory.mktemp("inputs")
    df = write_inputs(root, CONFIG)
    shutil.copytree(root / "nb", root / "nb+data")  # a model folder that also holds a dataset
    shutil.copy(root / "d.csv", root / "nb+data" / "d.csv")
    return root


def _digest(root: Path) -> dict:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def refused(capsys, argv, names, inputs, outputs=()):
    """Run ``gridnav argv``; assert the refusal contract (see the module docstring)."""
    before = {str(p): _digest(p) for p in inputs}
    existed = {str(o): os.path.lexists(o) for o in outputs}
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gridnav: error: "), err
    for name in [names] if isinstance(names, str) else names:
        assert name in lines[0], (name, lines[0])
    assert "Traceback" not in err and out == ""
    assert {str(p): _digest(p) for p in inputs} == before
    for o in outputs:
        if not existed[str(o)]:
            assert not os.path.lexists(o), f"{o} was left behind"
            parent = Path(o).parent
            if parent.exists():
                assert not [q for q in parent.iterdir() if ".part" in q.name], "a temporary file was left"
    return lines[0]


# ----------------------------------------------------------------------------- data files

def _csv_edit(env, tmp, row: int, column: str, value: str) -> Path:
    lines = (env / "d.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row + 1].split(",")
    cells[header.index(column)] = value
    lines[row + 1] = ",".join(cells)
    path = tmp / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _parquet_edit(env, tmp, column=None, values=None, meta=None) -> Path:
    """The Parquet dataset with one column replaced (any arrow type) and/or its metadata."""
    table = pq.read_table(env / "d.parquet")
    if column is not None:
        import pyarrow as pa

        table = table.set_column(table.schema.get_field_index(column), column, pa.array(values))
    md = dict(table.schema.metadata)
    if meta is not None:
        md[b"gridnav"] = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
    path = tmp / "bad.parquet"
    pq.write_table(table.replace_schema_metadata(md), path)
    return path


def _meta(env) -> dict:
    return json.loads(pq.read_schema(env / "d.parquet").metadata[b"gridnav"])


def _col(env, column, row, value):
    v = load_dataset(env / "d.parquet")[column].astype("float64" if isinstance(value, float) else "int64").tolist()
    v[row] = value
    return v


CSV_CASES = {  # id -> (row, column, value, words the message must hold)
    "sensor-70000-does-not-wrap": (3, "sensor_3", "70000", ["line 5", "'sensor_3'", "70000"]),
    "action-300-does-not-wrap": (2, "action", "300", ["line 4", "'action'", "300"]),
    "action-99": (0, "action", "99", ["'action'", "[0, 7]"]),
    "action-negative": (0, "action", "-1", ["'action'"]),
    "optimal-256": (1, "optimal_actions", "256", ["'optimal_actions'", "255"]),
    "optimal-without-action": (1, "optimal_actions", "0", ["'optimal_actions'", "does not contain"]),
    "string-in-sensor": (4, "sensor_0", "abc", ["'sensor_0'", "'abc'", "not a number"]),
    "nan-distance": (4, "distance_to_goal", "nan", ["'distance_to_goal'", "missing"]),
    "inf-direction": (4, "goal_direction", "inf", ["'goal_direction'", "inf"]),
    "negative-direction": (4, "goal_direction", "-0.5", ["'goal_direction'"]),
    "position-negative": (5, "position_x", "-3", ["'position_x'"]),
    "position-beyond-int16": (5, "position_y", "40000", ["'position_y'", "40000"]),
    "run-id-fraction": (6, "run_id", "1.5", ["'run_id'", "not an integer"]),
    "timestamp-beyond-int64": (6, "timestamp", "99999999999999999999999", ["'timestamp'"]),
    "sensor-beyond-the-edge": (0, "sensor_2", "998", ["'sensor_2'", "beyond"]),
    "distance-points-off-grid": (0, "distance_to_goal", "1400", ["'distance_to_goal'", "outside"]),
}


@pytest.mark.parametrize("case", CSV_CASES, ids=list(CSV_CASES))
def test_info_refuses_a_bad_csv_cell(env, tmp_path, capsys, case):
    row, column, value, words = CSV_CASES[case]
    bad = _csv_edit(env, tmp_path, row, column, value)
    refused(capsys, ["info", bad], ["bad.csv", *words], [env, tmp_path])


def test_truncated_last_row_names_the_line(env, tmp_path, capsys):
    text = (env / "d.csv").read_text()
    bad = tmp_path / "cut.csv"
    bad.write_text(text[: text.rstrip("\n").rfind(",") - 3])  # the last row loses its last fields
    n = len(text.splitlines())
    refused(capsys, ["info", bad], [f"line {n}", "missing"], [env, tmp_path])


@pytest.mark.parametrize("content, words", [
    (b"", "not a readable"), (b"\x00\xff\x10garbage\n", "not"), (b"a,b\n1,2\n", "missing columns"),
], ids=["empty", "binary", "foreign-columns"])
def test_info_refuses_a_file_that_is_no_dataset(tmp_path, capsys, content, words):
    (tmp_path / "x.csv").write_bytes(content)
    refused(capsys, ["info", tmp_path / "x.csv"], words, [tmp_path])


def test_an_extra_column_is_refused(env, tmp_path, capsys):
    df = pd.read_csv(env / "d.csv")
    df["secret"] = 1
    df.to_csv(tmp_path / "x.csv", index=False)
    refused(capsys, ["info", tmp_path / "x.csv"], "'secret'", [env, tmp_path])


def test_a_fifo_as_data_is_refused_without_blocking(tmp_path, capsys):
    os.mkfifo(tmp_path / "pipe.csv")
    refused(capsys, ["info", tmp_path / "pipe.csv"], "not a regular file", [])


PARQUET_CASES = {  # id -> (column, values-builder, metadata-builder, words)
    "sensor-int64-70000": ("sensor_1", lambda e: _col(e, "sensor_1", 7, 70000), None, ["row 7", "'sensor_1'", "70000"]),
    "action-int64-300": ("action", lambda e: _col(e, "action", 2, 300), None, ["row 2", "'action'", "300"]),
    "position-beyond-metadata-size": ("position_x", lambda e: _col(e, "position_x", 1, SIZE), None,
                                      ["'position_x'", f"[0, {SIZE - 1}]"]),
    "run-id-beyond-runs": ("run_id", lambda e: _col(e, "run_id", 0, CONFIG.runs), None, ["'run_id'"]),
    "nan-sensor": ("sensor_4", lambda e: _col(e, "sensor_4", 3, float("nan")), None, ["'sensor_4'", "missing"]),
    "strings-in-action": ("action", lambda e: ["N"] * len(_col(e, "action", 0, 0)), None, ["'action'", "'N'"]),
    "metadata-not-json": (None, None, lambda e: b"{not json", ["metadata", "not JSON"]),
    "metadata-unknown-key": (None, None, lambda e: {**_meta(e), "extra": 1}, ["metadata key 'extra'"]),
    "metadata-missing-config": (None, None, lambda e: {k: v for k, v in _meta(e).items() if k != "config"},
                                ["metadata key 'config'", "missing"]),
    "metadata-size-5000": (None, None, lambda e: _edit_meta(e, ["config", "world", "size"], 5000),
                           ["metadata key 'config.world.size'", "5000"]),
    "metadata-size-text": (None, None, lambda e: _edit_meta(e, ["config", "world", "size"], "big"),
                           ["'config.world.size'"]),
    "metadata-unknown-world-key": (None, None, lambda e: _edit_meta(e, ["config", "world", "lava"], 1),
                                   ["'config.world.lava'", "unknown"]),
    "metadata-runs-negative": (None, None, lambda e: _edit_meta(e, ["config", "runs"], -5), ["'config.runs'"]),
    "metadata-seed-mismatch": (None, None, lambda e: _edit_meta(e, ["seed"], 99), ["'seed'"]),
    "metadata-world-not-object": (None, None, lambda e: _edit_meta(e, ["config", "world"], [1, 2]),
                                  ["'config.world'"]),
}


def _edit_meta(env, keys, value):
    m = _meta(env)
    d = m
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value
    return m


@pytest.mark.parametrize("case", PARQUET_CASES, ids=list(PARQUET_CASES))
def test_train_refuses_a_bad_parquet(env, tmp_path, capsys, case):
    column, values, meta, words = PARQUET_CASES[case]
    bad = _parquet_edit(env, tmp_path, column, values(env) if values else None, meta(env) if meta else None)
    out = tmp_path / "model"
    refused(capsys, ["train", "--data", bad, "--model", "nb", "--out", out], ["bad.parquet", *words],
            [env, bad], [out])


@pytest.mark.parametrize("cut", [0.5, 0.97], ids=["half", "footer"])
def test_a_cut_parquet_is_refused_by_eda(env, tmp_path, capsys, cut):
    data = (env / "d.parquet").read_bytes()
    (tmp_path / "cut.parquet").write_bytes(data[: int(len(data) * cut)])
    refused(capsys, ["eda", "--data", tmp_path / "cut.parquet", "--out", tmp_path / "eda"], "not a readable",
            [env, tmp_path / "cut.parquet"], [tmp_path / "eda"])


@pytest.mark.parametrize("rows", [0, 1], ids=["header-only", "one-row"])
def test_header_only_and_one_row_files_load_but_train_and_eda_refuse(env, tmp_path, capsys, rows):
    lines = (env / "d.csv").read_text().splitlines()[: rows + 1]
    path = tmp_path / "small.csv"
    path.write_text("\n".join(lines) + "\n")
    assert len(load_dataset(path)) == rows  # a valid, small dataset
    refused(capsys, ["train", "--data", path, "--model", "rf", "--out", tmp_path / "m"],
            [f"has {rows} rows", "at least 2 rows per split"], [env, path], [tmp_path / "m"])
    refused(capsys, ["eda", "--data", path, "--out", tmp_path / "e"], "at least 20 rows", [env, path],
            [tmp_path / "e"])


def test_header_only_files_to_score_and_fidelity(env, tmp_path, capsys):
    table = pq.read_table(env / "d.parquet")
    pq.write_table(table.slice(0, 0), tmp_path / "empty.parquet")
    assert len(load_dataset(tmp_path / "empty.parquet")) == 0
    refused(capsys, ["score", "--model", env / "nb", "--data", tmp_path / "empty.parquet"], "no rows",
            [env, tmp_path])
    refused(capsys, ["fidelity", "--data", tmp_path / "empty.parquet", "--out", tmp_path / "f"], "no rows",
            [env, tmp_path / "empty.parquet"], [tmp_path / "f"])


def test_score_refuses_bad_data_before_predicting(env, tmp_path, capsys):
    bad = _csv_edit(env, tmp_path, 0, "action", "300")
    refused(capsys, ["score", "--model", env / "nb", "--data", bad, "--json", tmp_path / "s.json"], "'action'",
            [env, bad], [tmp_path / "s.json"])


def test_fidelity_refuses_edited_metadata(env, tmp_path, capsys):
    bad = _parquet_edit(env, tmp_path, meta=_edit_meta(env, ["config", "world", "obstacle_prob"], 7))
    refused(capsys, ["fidelity", "--data", bad, "--out", tmp_path / "fid"], "'config.world.obstacle_prob'",
            [env, bad], [tmp_path / "fid"])


# ----------------------------------------------------------------------------- model folders

def _forge(folder: Path, edit) -> None:
    """Edit a manifest and re-sign it, so that only the field checks can catch the edit."""
    m = json.loads((folder / MANIFEST).read_text())
    m.pop("manifest_sha256")
    edit(m)
    m["manifest_sha256"] = hashlib.sha256(_canonical(m)).hexdigest()
    (folder / MANIFEST).write_text(json.dumps(m))


def _set(key, value):
    def edit(m):
        m[key] = value
    return edit


MANIFEST_CASES = {  # id -> (model, edit, words)
    "model-name-unknown": ("nb", _set("model_name", "gpt"), ["'model_name'"]),
    "model-name-other-kind": ("nb", _set("model_name", "xgb"), ["'kind'"]),
    "feature-set-unknown": ("nb", _set("feature_set", "everything"), ["'feature_set'"]),
    "feature-names-edited": ("nb", _set("feature_names", ["sensor_0"]), ["'feature_names'"]),
    "n-features-wrong": ("nb", _set("n_features", 3), ["'n_features'"]),
    "classes-99": ("nb", _set("classes", [0, 1, 99]), ["'classes'"]),
    "classes-text": ("nb", _set("classes", "all"), ["'classes'"]),
    "classes-not-the-weights": ("nb", _set("classes", [0, 1]), ["'classes'", "weights"]),
    "versions-not-strings": ("nb", lambda m: m["versions"].update(numpy=2), ["'versions'"]),
    "unknown-field": ("nb", _set("run_this", "rm -rf /"), ["'run_this'", "unknown"]),
    "missing-field": ("nb", lambda m: m.pop("classes"), ["'classes'", "missing"]),
    "files-extra-entry": ("nb", lambda m: m["files"].update({"../x": {"sha256": "0" * 64, "bytes": 1}}),
                          ["'files'"]),
    "format-version-text": ("nb", _set("format_version", "1"), ["format_version"]),
    "mlp-params-unknown-key": ("mlp", lambda m: m["estimator_params"].update(evil=1), ["'estimator_params'", "'evil'"]),
    "mlp-layers-inconsistent": ("mlp", lambda m: m["estimator_params"].update(hidden_layers=[7, 7, 7]),
                                ["'estimator_fitted'", "n_layers"]),
    "mlp-fitted-wrong-type": ("mlp", lambda m: m["estimator_fitted"].update(n_epochs_="many"), ["'estimator_fitted'"]),
}


@pytest.mark.parametrize("case", MANIFEST_CASES, ids=list(MANIFEST_CASES))
def test_score_refuses_a_forged_manifest(env, tmp_path, capsys, case):
    name, edit, words = MANIFEST_CASES[case]
    folder = tmp_path / name
    shutil.copytree(env / name, folder)
    _forge(folder, edit)
    refused(capsys, ["score", "--model", folder, "--data", env / "d.parquet"], [MANIFEST, *words], [env, folder])
    with pytest.raises(ModelFileError):
        load_model(folder)


def _forge_scaler(folder: Path, key: str, value: float) -> None:
    """Set the MLP's scaler array ``key`` to ``value`` and re-sign the weights and the manifest,
    as a tamperer who knows the format would."""
    from safetensors.numpy import load_file, save_file

    w = folder / "model.safetensors"
    t = load_file(str(w))
    t[key] = np.full_like(t[key], value)
    save_file(t, str(w))
    data = w.read_bytes()
    _forge(folder, lambda m: m["files"]["model.safetensors"].update(sha256=hashlib.sha256(data).hexdigest(),
                                                                     bytes=len(data)))


@pytest.mark.parametrize("key, value", [("scaler.scale", 0.0), ("scaler.mean", np.inf), ("scaler.scale", -1.0),
                                        ("scaler.var", np.nan)])
def test_score_refuses_a_resigned_mlp_with_a_broken_scaler(env, tmp_path, capsys, key, value):
    folder = tmp_path / "mlp"
    shutil.copytree(env / "mlp", folder)
    _forge_scaler(folder, key, value)
    refused(capsys, ["score", "--model", folder, "--data", env / "d.parquet"], ["scaler"], [env, folder])


def test_evaluate_refuses_an_unsigned_manifest_edit(env, tmp_path, capsys):
    shutil.copytree(env / "nb", tmp_path / "nb")
    m = json.loads((tmp_path / "nb" / MANIFEST).read_text())
    m["classes"] = [0, 1, 2]
    (tmp_path / "nb" / MANIFEST).write_text(json.dumps(m))
    refused(capsys, ["evaluate", "--policy", tmp_path / "nb", "--worlds", 3, "--json", tmp_path / "e.json"],
            "sha256", [env, tmp_path / "nb"], [tmp_path / "e.json"])


def test_a_manifest_that_is_not_json(env, tmp_path, capsys):
    shutil.copytree(env / "nb", tmp_path / "nb")
    (tmp_path / "nb" / MANIFEST).write_bytes(b"\x89PNG not json")
    refused(capsys, ["record", "--policy", tmp_path / "nb", "--out", tmp_path / "r.rrd"], "not a readable manifest",
            [env, tmp_path / "nb"], [tmp_path / "r.rrd"])


# ----------------------------------------------------------------------------- output paths

def _alias_cases(env, tmp):
    nb = env / "nb"
    return {
        "train-json-is-the-data": (["train", "--data", env / "d.parquet", "--model", "nb", "--out", tmp / "m",
                                    "--json", env / "d.parquet"], "--json", [tmp / "m"]),
        "train-out-holds-the-data": (["train", "--data", env / "nb+data" / "d.csv", "--model", "nb", "--out",
                                      env / "nb+data"], ["--out", "replacing the folder would delete it"], []),
        "train-out-is-the-data": (["train", "--data", env / "d.csv", "--model", "nb", "--out", env / "d.csv"],
                                  "--out", []),
        "evaluate-json-is-the-manifest": (["evaluate", "--policy", nb, "--worlds", 2, "--json", nb / MANIFEST],
                                          "--json", []),
        "evaluate-out-inside-the-policy": (["evaluate", "--policy", nb, "--worlds", 2, "--out", nb / "r.md"],
                                           "--out", [nb / "r.md"]),
        "evaluate-json-is-the-out": (["evaluate", "--policy", "expert", "--worlds", 2, "--out", tmp / "r.md",
                                      "--json", tmp / "r.md"], "--json", [tmp / "r.md"]),
        "score-json-is-the-data": (["score", "--model", nb, "--data", env / "d.csv", "--json", env / "d.csv"],
                                   "--json", []),
        "score-json-in-the-model": (["score", "--model", nb, "--data", env / "d.csv", "--json", nb / "s.json"],
                                    "--json", [nb / "s.json"]),
        "record-inside-the-policy": (["record", "--policy", nb, "--out", nb / "x.rrd"], "--out", [nb / "x.rrd"]),
        "video-inside-the-policy": (["video", "--policy", nb, "--out", nb / "x.mp4"], "--out", [nb / "x.mp4"]),
        "fidelity-json-is-the-data": (["fidelity", "--data", env / "d.parquet", "--out", tmp / "f", "--json",
                                       env / "d.parquet"], "--json", [tmp / "f"]),
        "eda-out-is-the-data": (["eda", "--data", env / "d.parquet", "--out", env / "d.parquet"], "--out", []),
        "generate-wrong-suffix": (["generate", "--runs", 2, "--out", tmp / "d.txt"], ".parquet or .csv", [tmp / "d.txt"]),
        "generate-format-disagrees": (["generate", "--runs", 2, "--format", "csv", "--out", tmp / "d.parquet"],
                                      ".csv", [tmp / "d.parquet"]),
        "generate-trailing-slash": (["generate", "--runs", 2, "--out", str(tmp / "new") + "/"], "ends in '/'",
                                    [tmp / "new"]),
        "generate-out-is-a-folder": (["generate", "--runs", 2, "--out", env / "nb"], "folder", []),
        "generate-out-is-a-device": (["generate", "--runs", 2, "--out", "/dev/null"], "not a regular file", []),
        "record-wrong-suffix": (["record", "--out", tmp / "x.mp4"], ".rrd", [tmp / "x.mp4"]),
        "video-wrong-suffix": (["video", "--out", tmp / "x.rrd"], ".mp4", [tmp / "x.rrd"]),
        "evaluate-md-as-json": (["evaluate", "--worlds", 2, "--policy", "expert", "--out", tmp / "r.json"], ".md",
                                [tmp / "r.json"]),
        "score-json-suffix": (["score", "--model", nb, "--data", env / "d.csv", "--json", tmp / "s.txt"], ".json",
                              [tmp / "s.txt"]),
        "dagger-out-is-a-file": (["dagger", "--runs", 5, "--out", env / "d.csv"], "not a folder", []),
    }


ALIAS_IDS = list(_alias_cases(Path("/"), Path("/")))


@pytest.mark.parametrize("case", ALIAS_IDS, ids=ALIAS_IDS)
def test_outputs_never_alias_inputs_or_special_files(env, tmp_path, capsys, case):
    argv, words, outputs = _alias_cases(env, tmp_path)[case]
    refused(capsys, argv, words, [env], outputs)
    if "device" in case:
        assert Path("/dev/null").is_char_device()


def test_a_fifo_and_a_symlink_as_output_are_refused(env, tmp_path, capsys):
    os.mkfifo(tmp_path / "pipe.parquet")
    refused(capsys, ["generate", "--runs", 2, "--out", tmp_path / "pipe.parquet"], "FIFO", [env])
    assert (tmp_path / "pipe.parquet").is_fifo()
    (tmp_path / "link.json").symlink_to(env / "d.csv")
    refused(capsys, ["score", "--model", env / "nb", "--data", env / "d.csv", "--json", tmp_path / "link.json"],
            "symlink", [env])
    assert (tmp_path / "link.json").is_symlink()


def test_the_library_refuses_the_same_paths(env, tmp_path):
    df = load_dataset(env / "d.parquet")
    with pytest.raises(DatasetError, match="ends in '/'"):
        save_dataset(df, str(tmp_path / "x") + "/")
    os.mkfifo(tmp_path / "p.parquet")
    with pytest.raises(DatasetError, match="FIFO"):
        save_dataset(df, tmp_path / "p.parquet")
    with pytest.raises(OutputPathError, match="an input"):
        check_out_path(env / "d.csv", inputs=[env / "d.csv"])
    assert not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- numbers

NUMBER_CASES = {  # id -> (argv, words)
    "generate-runs-1e12": (["generate", "--runs", 10**12], ["--runs", "100000000"]),
    "generate-runs-negative": (["generate", "--runs", -5], ["--runs"]),
    "generate-size-100000": (["generate", "--runs", 2, "--size", 100000], ["--size", "1000"]),
    "generate-walls-1e9": (["generate", "--runs", 2, "--walls", 10**9], ["--walls", "wall_count"]),
    "generate-workers-1e6": (["generate", "--runs", 2, "--workers", 10**6], ["--workers", "256"]),
    "generate-seed-2**64": (["generate", "--runs", 2, "--seed", 2**64], ["--seed"]),
    "generate-prob-nan": (["generate", "--runs", 2, "--obstacle-prob", "nan"], ["--obstacle-prob"]),
    "world-size-negative": (["world", "--size", -20], ["--size"]),
    "evaluate-worlds-1e9": (["evaluate", "--policy", "expert", "--worlds", 10**9], ["--worlds"]),
    "evaluate-seed-negative": (["evaluate", "--policy", "expert", "--seed", -1], ["--seed"]),
    "evaluate-loop-window-negative": (["evaluate", "--policy", "expert", "--loop-window", -1], ["--loop-window"]),
    "evaluate-loop-window-1e9": (["evaluate", "--policy", "expert", "--loop-window", 10**9],
                                 ["--loop-window", "1000000"]),
    "record-episodes-0": (["record", "--episodes", 0], ["--episodes"]),
    "record-episodes-1e9": (["record", "--episodes", 10**9], ["--episodes"]),
    "video-fps-1e9": (["video", "--fps", 1e9], ["--fps"]),
    "video-width-1e6": (["video", "--width", 10**6], ["--width"]),
    "video-height-negative": (["video", "--height", -1], ["--height"]),
    "video-frames-per-step-1e6": (["video", "--frames-per-step", 10**6], ["--frames-per-step"]),
    "dagger-iterations-1e6": (["dagger", "--iterations", 10**6], ["--iterations"]),
    "dagger-eval-worlds-0": (["dagger", "--eval-worlds", 0], ["--eval-worlds"]),
    "dagger-beta-2": (["dagger", "--beta", 2], ["--beta"]),
    "demo-worlds-1e9": (["demo", "--worlds", 10**9], ["--worlds"]),
    "demo-seed-negative": (["demo", "--seed", -1], ["--seed"]),
    "fidelity-radius-0.7": (["fidelity", "--preset", "paper-3k", "--agent-radius", 0.7], ["--agent-radius"]),
    "fidelity-substeps-1e9": (["fidelity", "--preset", "paper-3k", "--substeps", 10**9], ["--substeps"]),
    "fidelity-noise-inf": (["fidelity", "--preset", "paper-3k", "--noise", "inf"], ["--noise"]),
    "fidelity-samples-negative": (["fidelity", "--preset", "paper-3k", "--samples-per-move", -1], ["samples_per_move"]),
    "reproduce-workers-1e6": (["reproduce", "table3", "--workers", 10**6], ["--workers"]),
    "reproduce-runs-0": (["reproduce", "table3", "--runs", 0], ["--runs"]),
    "train-test-size-1.5": (["train", "--test-size", 1.5], ["--test-size"]),
    "train-seed-2**40": (["train", "--seed", 2**40], ["--seed"]),
    "train-jobs-1e6": (["train", "--jobs", 10**6], ["--jobs"]),
    # numbers that were inside the stated range and crashed: the ranges now say what works
    "rl-seed-2**32": (["rl", "--seed", 2**32], ["--seed", "4294967295"]),
    "fidelity-seed-2**32": (["fidelity", "--preset", "paper-3k", "--seed", 2**32], ["--seed", "4294967295"]),
    "video-fps-0.0001": (["video", "--fps", 0.0001], ["--fps"]),
}


@pytest.mark.parametrize("case", NUMBER_CASES, ids=list(NUMBER_CASES))
def test_huge_and_negative_numbers(env, tmp_path, capsys, case):
    argv, words = NUMBER_CASES[case]
    argv = list(argv)
    needs = {"generate": ["--out", tmp_path / "o.parquet"], "record": ["--out", tmp_path / "o.rrd"],
             "video": ["--out", tmp_path / "o.mp4"], "dagger": ["--out", tmp_path / "o"],
             "demo": ["--out", tmp_path / "o"], "fidelity": ["--out", tmp_path / "o"],
             "reproduce": ["--out", tmp_path / "o", "--data-dir", tmp_path / "dd"],
             "train": ["--data", env / "d.parquet", "--model", "nb", "--out", tmp_path / "o"],
             "evaluate": ["--json", tmp_path / "o.json"], "world": [], "rl": ["--out", tmp_path / "o"]}[argv[0]]
    refused(capsys, argv + needs, [*words, "out of range"], [env], [tmp_path / "o", tmp_path / "o.parquet",
                                                                    tmp_path / "o.rrd", tmp_path / "o.mp4",
                                                                    tmp_path / "o.json", tmp_path / "dd"])


PARAM_CASES = {  # id -> (model, --param, words)
    "rf-trees-1e9": ("rf", "n_estimators=1000000000", ["n_estimators", "5000"]),
    "rf-trees-negative": ("rf", "n_estimators=-3", ["n_estimators"]),
    "rf-unknown-key": ("rf", "lava=1", ["lava"]),
    "rf-depth-text": ("rf", "max_depth=deep", ["max_depth"]),
    "rf-criterion-bad": ("rf", "criterion=chaos", ["criterion"]),
    "logreg-C-negative": ("logreg", "C=-1", ["'C'"]),
    "mlp-huge-layer": ("mlp", "hidden_layers=[100000]", ["hidden_layers"]),
    "mlp-learning-rate-text": ("mlp", "learning_rate=fast", ["learning_rate"]),
    "xgb-learning-rate-text": ("xgb", "learning_rate=fast", ["learning_rate='fast'"]),
    "xgb-subsample-2": ("xgb", "subsample=2", ["subsample"]),
    "knn-neighbours-0": ("knn", "n_neighbors=0", ["n_neighbors"]),
    "not-key-value": ("nb", "novalue", ["key=value"]),
}


@pytest.mark.parametrize("case", PARAM_CASES, ids=list(PARAM_CASES))
def test_param_overrides_are_checked_by_the_model(env, tmp_path, capsys, case):
    model, param, words = PARAM_CASES[case]
    refused(capsys, ["train", "--data", env / "d.parquet", "--model", model, "--param", param, "--out",
                     tmp_path / "m", "--json", tmp_path / "m.json"], ["--param", *words], [env],
            [tmp_path / "m", tmp_path / "m.json"])


def test_every_number_flag_states_its_range():
    """Every add_argument with a numeric type in every command goes through int_in/number_in
    with the flag's own range (not the generic 32-bit ``integer``/``positive_int``/``number``)."""
    from gridnav.app import args as cli_args
    from gridnav.app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    seen = 0
    for name, p in sub.choices.items():
        for action in p._actions:
            t = action.type
            if t is None or t is str or isinstance(t, type) or t.__name__ == "out_file":
                continue
            seen += 1
            assert t not in (cli_args.integer, cli_args.positive_int, cli_args.number), (name, action.dest)
            assert "[" in t.__name__ or "(" in t.__name__, (name, action.dest, t.__name__)
            with pytest.raises(Exception):
                t("1e400")
    assert seen >= 40


def test_column_rules_cover_every_column():
    assert set(COLUMN_RULES) == set(DTYPES)
    for name, rule in COLUMN_RULES.items():
        lo, hi, _ = rule.bounds(SIZE, CONFIG.runs)
        info = np.iinfo(rule.dtype) if np.dtype(rule.dtype).kind in "iu" else None
        if info is not None:  # the range fits the dtype: a checked value can never wrap
            assert info.min <= lo and hi <= info.max, name


def test_readme_states_the_column_rules():
    """docs/datasets.md's table is COLUMN_RULES (dtype and range per column), so the docs cannot drift."""
    text = (Path(__file__).parent.parent / "docs" / "datasets.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 3 and cells[1] in DTYPES.values():
            for name in cells[0].replace("sensor_0..sensor_7", ",".join(f"sensor_{i}" for i in range(8))).split(","):
                rows[name.strip()] = (cells[1], cells[2])
    words = {"size-1": "size - 1", "runs-1": "runs - 1", "diagonal": "(size - 1) * sqrt(2)", "2pi": "2*pi"}
    assert set(rows) == set(COLUMN_RULES)
    for name, rule in COLUMN_RULES.items():
        hi = words.get(rule.hi, rule.hi) if isinstance(rule.hi, str) else ("2^62" if rule.hi == 2**62 else str(rule.hi))
        close = ")" if rule.hi == "2pi" else "]"
        assert rows[name] == (rule.dtype, f"[{rule.lo:g}, {hi}{close}"), name


def test_special_input_files_are_refused_without_reading(tmp_path, capsys):
    os.mkfifo(tmp_path / "map.txt")
    refused(capsys, ["fidelity", "--map", tmp_path / "map.txt", "--out", tmp_path / "f"], "--map", [],
            [tmp_path / "f"])
    (tmp_path / "m").mkdir()
    with open(tmp_path / "m" / MANIFEST, "wb") as fh:
        fh.truncate(2**24 + 1)  # sparse: a huge manifest is refused before it is read
    refused(capsys, ["score", "--model", tmp_path / "m", "--data", tmp_path / "m"], "larger than", [])


@pytest.mark.parametrize("model, items, want", [
    ("rf", ["n_estimators=5", "max_depth=3"], {"n_estimators": 5, "max_depth": 3}),
    ("mlp", ["hidden_layers=[8, 4]", "learning_rate=0.01"], {"hidden_layers": [8, 4], "learning_rate": 0.01}),
    ("xgb", ["n_estimators=20", "subsample=0.5"], {"n_estimators": 20, "subsample": 0.5}),
    ("svm", ["C=2.5"], {"C": 2.5}),
])
def test_valid_param_overrides_pass_the_same_checks(model, items, want):
    from gridnav.app.args import model_params

    assert model_params(model, items) == want


# ----------------------------------------------------------------------------- names

BAD_NAME = os.fsdecode(b"bad\xff")  # a name that is not UTF-8 (a surrogate once decoded)


@pytest.mark.parametrize("argv, suffix", [(["generate", "--runs", 5], ".parquet"), (["record", "--episodes", 1], ".rrd"),
                                          (["video", "--episodes", 1], ".mp4"), (["dagger", "--iterations", 0], ""),
                                          (["evaluate", "--policy", "expert", "--worlds", 2, "--json"], ".json")])
def test_an_output_name_that_is_not_utf8_is_refused_in_one_line(tmp_path, capsys, argv, suffix):
    out = tmp_path / (BAD_NAME + suffix)
    argv = argv + [out] if argv[-1] == "--json" else argv + ["--out", out]
    refused(capsys, argv, ["not a UTF-8 name", "bad\\xff"], [], [out])


def test_an_input_name_that_is_not_utf8_is_refused_in_one_line(env, tmp_path, capsys):
    data = tmp_path / (BAD_NAME + ".parquet")
    shutil.copy(env / "d.parquet", data)
    refused(capsys, ["info", data], ["not a UTF-8 name"], [tmp_path])


def test_printing_after_the_commit_cannot_fail_on_a_narrow_terminal_encoding(tmp_path):
    """With an ASCII-only stdout, the summary line naming 'é.parquet' is escaped, not a
    UnicodeEncodeError after the file was written."""
    import subprocess
    import sys

    out = tmp_path / "é.parquet"
    r = subprocess.run([sys.executable, "-m", "gridnav.app.cli", "generate", "--runs", "5", "--out", str(out)],
                       capture_output=True, env={**os.environ, "PYTHONIOENCODING": "ascii"},
                       cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0 and r.stderr == b"", r.stderr
    assert b"\\xe9.parquet" in r.stdout and out.is_file()


def test_a_10_mb_csv_of_commas_is_refused_quickly_in_one_line(tmp_path, capsys):
    """A header, one row, then 10^7 commas on one line: refused in one line (it once ran for
    minutes at 5 GB of memory)."""
    from gridnav.dataset import columns

    path = tmp_path / "commas.csv"
    path.write_text(",".join(columns(8)) + "\n" + ",".join(["0"] * len(columns(8))) + "\n" + "," * 10**7 + "\n")
    refused(capsys, ["info", path], ["commas.csv"], [tmp_path])


@pytest.mark.parametrize("command", ["eda", "fidelity"])
def test_a_report_refuses_a_folder_of_another_kind_and_replaces_it_whole_when_forced(env, tmp_path, capsys, command):
    """A report's --out that holds other files (here a model folder) is refused in one line,
    the folder unchanged; a re-run over the report's own files is allowed (they are replaced
    together); --force replaces the folder whole, so only the report's files remain."""
    from gridnav.experiments.eda import EDA_FILES
    from gridnav.experiments.fidelity_output import REPORT_FILES

    own = EDA_FILES if command == "eda" else REPORT_FILES
    argv = ["eda", "--data", env / "d.parquet"] if command == "eda" else \
        ["fidelity", "--data", env / "d.parquet", "--closed-loop-worlds", "0"]
    folder = tmp_path / "nb"
    shutil.copytree(env / "nb", folder)
    refused(capsys, argv + ["--out", folder], ["--out", "not this report's", "--force"], [env, folder])
    assert main([str(a) for a in argv + ["--out", folder, "--force"]]) == 0
    assert sorted(p.name for p in folder.iterdir()) == sorted(own)
    assert main([str(a) for a in argv + ["--out", folder]]) == 0  # a re-run over its own files
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nb"]  # no staging or old folder left
