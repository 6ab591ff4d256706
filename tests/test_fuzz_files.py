"""Property tests: valid dataset files (Parquet and CSV) and model manifests mutated at random
(bytes flipped, files cut, cells and metadata edited to random values, manifest fields edited
and re-signed). Loading never raises anything but gridnav's own errors (GridnavError), and a
file that loads never holds a value outside its column's range (COLUMN_RULES)."""

from __future__ import annotations

import hashlib
import json
import shutil
import string

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.dataset import (
    COLUMN_RULES, COLUMNS, DTYPES, MAX_SIZE, DatasetConfig, dataset_config, load_dataset,
)
from gridnav.errors import GridnavError
from gridnav.models import load_model
from gridnav.models.manifest import check_manifest
from gridnav.models.persist import MANIFEST, _canonical
from gridnav.world import WorldConfig
from inputs import write_inputs

CONFIG = DatasetConfig(runs=12, world=WorldConfig(size=10, min_start_goal_distance=4.0), seed=11)
FUZZ = settings(max_examples=40, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    write_inputs(root, CONFIG)
    return root


def assert_within_rules(df) -> None:
    """Every column of a loaded frame has its rule's dtype and lies in its rule's range."""
    meta = df.attrs.get("gridnav")
    size = meta["config"]["world"]["size"] if meta else MAX_SIZE
    runs = meta["config"]["runs"] if meta else 2**40
    assert list(df.columns) in (COLUMNS, COLUMNS[:-1])
    for c in df.columns:
        assert str(df[c].dtype) == DTYPES[c], c
        if len(df) == 0:
            continue
        lo, hi, hi_open = COLUMN_RULES[c].bounds(size, runs)
        v = df[c].to_numpy()
        assert np.all(np.isfinite(v.astype(np.float64))), c
        assert v.min() >= lo and (v.max() < hi if hi_open else v.max() <= hi), (c, v.min(), v.max())
    if "optimal_actions" in df and len(df):
        assert np.all((df["optimal_actions"].to_numpy().astype(int) >> df["action"].to_numpy().astype(int)) & 1)
    if meta:
        assert isinstance(dataset_config(df), DatasetConfig)


def load_or_refuse(path):
    """load_dataset's result, or None if it refused with a gridnav error (anything else fails)."""
    try:
        df = load_dataset(path)
    except GridnavError as exc:
        assert "\n" not in str(exc)
        return None
    assert_within_rules(df)
    return df


def _flip(data: bytes, flips) -> bytes:
    b = bytearray(data)
    for pos, value in flips:
        b[pos % len(b)] = value
    return bytes(b)


flips = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8)


@FUZZ
@given(fmt=st.sampled_from(["parquet", "csv"]), flips=flips)
def test_flipped_bytes(files, fmt, flips):
    out = files / f"flip.{fmt}"
    out.write_bytes(_flip((files / f"d.{fmt}").read_bytes(), flips))
    load_or_refuse(out)


@FUZZ
@given(fmt=st.sampled_from(["parquet", "csv"]), keep=st.floats(0.0, 1.0))
def test_cut_files(files, fmt, keep):
    data = (files / f"d.{fmt}").read_bytes()
    out = files / f"cut.{fmt}"
    out.write_bytes(data[: int(len(data) * keep)])
    load_or_refuse(out)


cell_values = st.one_of(
    st.integers(-(2**70), 2**70), st.integers(-3, 300), st.floats(allow_nan=True, allow_infinity=True),
    st.text(alphabet=string.ascii_letters + string.digits + " .-+e_", max_size=8),
)


@FUZZ
@given(row=st.integers(0, 10**6), column=st.sampled_from(COLUMNS), value=cell_values)
def test_csv_cells_edited(files, row, column, value):
    lines = (files / "d.csv").read_text().splitlines()
    header = lines[0].split(",")
    r = 1 + row % (len(lines) - 1)
    cells = lines[r].split(",")
    cells[header.index(column)] = str(value)
    out = files / "edit.csv"
    out.write_text("\n".join(lines[:r] + [",".join(cells)] + lines[r + 1:]) + "\n")
    df = load_or_refuse(out)
    if df is not None and isinstance(value, int):
        assert int(df[column].iloc[r - 1]) == value  # accepted means exactly this value: no wrap


@FUZZ
@given(row=st.integers(0, 10**6), column=st.sampled_from(COLUMNS),
       value=st.one_of(st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
                       st.text(max_size=5), st.none()))
def test_parquet_cells_edited(files, row, column, value):
    table = pq.read_table(files / "d.parquet")
    values = table.column(column).to_pylist()
    values[row % len(values)] = value
    kind = (pa.int64() if isinstance(value, int) else pa.float64() if isinstance(value, float)
            else pa.string() if isinstance(value, str) else table.schema.field(column).type)
    if kind == pa.string():
        values = [None if v is None else str(v) for v in values]
    elif kind == pa.float64():
        values = [None if v is None else float(v) for v in values]
    col = pa.array(values, type=kind)
    out = files / "edit.parquet"
    pq.write_table(table.set_column(table.schema.get_field_index(column), column, col), out)
    df = load_or_refuse(out)
    if df is not None and isinstance(value, int):
        assert int(df[column].iloc[row % len(values)]) == value


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=False), st.text(max_size=6)),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=6,
)


def _paths(d, prefix=()):
    """Every key path of a nested dict."""
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def _edit(d: dict, path: tuple, value, delete: bool) -> dict:
    d = json.loads(json.dumps(d))
    node = d
    for k in path[:-1]:
        node = node[k]
    if delete:
        node.pop(path[-1])
    else:
        node[path[-1]] = value
    return d


@FUZZ
@given(pick=st.integers(0, 10**6), value=json_values, delete=st.booleans(), new_key=st.booleans())
def test_metadata_edited(files, pick, value, delete, new_key):
    table = pq.read_table(files / "d.parquet")
    meta = json.loads(table.schema.metadata[b"gridnav"])
    paths = list(_paths(meta))
    path = paths[pick % len(paths)]
    if new_key:
        path = path[:-1] + ("k" + str(pick % 7),)
    meta = _edit(meta, path, value, delete and not new_key)
    out = files / "meta.parquet"
    pq.write_table(table.replace_schema_metadata({b"gridnav": json.dumps(meta).encode()}), out)
    load_or_refuse(out)


@FUZZ
@given(name=st.sampled_from(["nb", "mlp"]), pick=st.integers(0, 10**6), value=json_values, delete=st.booleans(),
       resign=st.booleans())
def test_manifests_edited(files, name, pick, value, delete, resign):
    folder = files / f"{name}-edit"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(files / name, folder)
    m = json.loads((folder / MANIFEST).read_text())
    m.pop("manifest_sha256")
    paths = list(_paths(m))
    m = _edit(m, paths[pick % len(paths)], value, delete)
    if resign:
        m["manifest_sha256"] = hashlib.sha256(_canonical(m)).hexdigest()
    (folder / MANIFEST).write_text(json.dumps(m))
    try:
        model = load_model(folder)
    except GridnavError as exc:
        assert "\n" not in str(exc)
        return
    check_manifest({k: v for k, v in model.manifest.items() if k != "manifest_sha256"}, folder)
    assert set(int(c) for c in model.classes_) <= set(range(8))


@FUZZ
@given(flips=flips)
def test_manifest_bytes_flipped(files, flips):
    folder = files / "nb-flip"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(files / "nb", folder)
    (folder / MANIFEST).write_bytes(_flip((folder / MANIFEST).read_bytes(), flips))
    try:
        load_model(folder)
    except GridnavError:
        pass
