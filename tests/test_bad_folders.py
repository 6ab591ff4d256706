"""Tampered RL policy, GRU and egomap folders: every one refused by ``gridnav evaluate --policy`` with
exit 2 and one line naming the problem, before any network is built from it, the folder
unchanged (the refusal contract of tests/test_bad_input.py)."""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest
import torch

from gridnav.rl.policy import META, WEIGHTS, PolicyNet, load_policy, save_policy
from gridnav.errors import ModelFileError
from gridnav.features import feature_columns
from test_bad_input import refused


def refused_tampered(capsys, tmp_path, folder, tamper, words, load=None):
    """Copy ``folder``, ``tamper`` with the copy, and assert that ``load`` (a library loader, if
    given) raises ModelFileError and that ``gridnav evaluate --policy`` refuses it in one line,
    leaving it unchanged and writing nothing."""
    d = tmp_path / folder.name
    shutil.copytree(folder, d)
    tamper(d)
    if load is not None:
        with pytest.raises(ModelFileError):
            load(d)
    refused(capsys, ["evaluate", "--policy", d, "--worlds", 3, "--json", tmp_path / "e.json"], words, [d],
            [tmp_path / "e.json"])


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """A valid policy folder (an untrained 10 -> 16 -> 16 -> 8 net on dist+dir observations)."""
    torch.manual_seed(0)
    return save_policy(PolicyNet(10, (16, 16), "tanh"), tmp_path_factory.mktemp("p") / "ppo",
                       {"features": "dist+dir"}, {"algo": "ppo"})


def _meta(edit):
    def apply(d):
        meta = json.loads((d / META).read_text())
        edit(meta)
        (d / META).write_text(json.dumps(meta))
    return apply


def _text(text: str | bytes):
    def apply(d):
        (d / META).write_bytes(text if isinstance(text, bytes) else text.encode())
    return apply


def _weights(make):
    def apply(d):
        make(d / WEIGHTS)
    return apply


def _save_tensors(tensors: dict):
    from safetensors.torch import save_file

    return lambda path: save_file(tensors, str(path))


def _state(edit):
    from safetensors.torch import load_file, save_file

    def apply(path):
        state = load_file(str(path))
        edit(state)
        save_file(state, str(path))
    return apply


def _nan(state):
    state["net.0.weight"][0, 0] = float("nan")


def _double(state):
    for k in state:
        state[k] = state[k].double()


CASES = {  # id -> (tamper, words in the one line)
    "hidden-negative": (_meta(lambda m: m.update(hidden=[-1, 64])), ["hidden"]),
    "hidden-10**12": (_meta(lambda m: m.update(hidden=[10**12, 64])), ["hidden"]),
    "hidden-a-string": (_meta(lambda m: m.update(hidden="16,16")), ["hidden"]),
    "hidden-9-layers": (_meta(lambda m: m.update(hidden=[16] * 9)), ["hidden"]),
    "hidden-too-many-weights": (_meta(lambda m: m.update(hidden=[4096] * 8)), ["hidden", "weights"]),
    "obs-dim-0": (_meta(lambda m: m.update(obs_dim=0)), ["obs_dim"]),
    "obs-dim-a-float": (_meta(lambda m: m.update(obs_dim=10.0)), ["obs_dim"]),
    "obs-dim-not-the-envs": (_meta(lambda m: m.update(obs_dim=12)), ["obs_dim"]),
    "rays-not-the-obs-dim": (_meta(lambda m: m["env_kwargs"].update(rays=16)), ["obs_dim", "18"]),
    "n-out-7": (_meta(lambda m: m.update(n_out=7)), ["n_out"]),
    "info-removed": (_meta(lambda m: m.pop("info")), ["info", "missing"]),
    "unknown-field": (_meta(lambda m: m.update(extra=1)), ["extra", "unknown"]),
    "env-kwargs-a-list": (_meta(lambda m: m.update(env_kwargs=[1, 2])), ["env_kwargs"]),
    "env-kwargs-bad-value": (_meta(lambda m: m["env_kwargs"].update(size=-3)), ["env_kwargs", "size"]),
    "env-kwargs-unknown-key": (_meta(lambda m: m["env_kwargs"].update(colour=1)), ["env_kwargs"]),
    "info-a-list": (_meta(lambda m: m.update(info=[])), ["info"]),
    "env-a-number": (_meta(lambda m: m.update(env=3)), ["env"]),
    "activation-sigmoid": (_meta(lambda m: m.update(activation="sigmoid")), ["activation"]),
    "format-other": (_meta(lambda m: m.update(format="sb3")), ["not a gridnav-rl-policy"]),
    "version-2": (_meta(lambda m: m.update(version=2)), ["not a gridnav-rl-policy"]),
    "box-without-squash": (_meta(lambda m: m.update(kind="box")), ["kind", "squash"]),
    "transform-infinite-offset": (_meta(lambda m: m.update(obs_transform={"offset": [float("inf")] + [0.0] * 9,
                                                                          "scale": [1.0] * 10, "kinds": ["linear"] * 10})),
                                  ["obs_transform"]),
    "transform-zero-scale": (_meta(lambda m: m.update(obs_transform={"offset": [0.0] * 10, "scale": [0.0] * 10,
                                                                     "kinds": ["linear"] * 10})), ["obs_transform"]),
    "transform-other-length": (_meta(lambda m: m.update(obs_transform={"offset": [0.0] * 9, "scale": [1.0] * 9,
                                                                       "kinds": ["linear"] * 9})), ["obs_transform"]),
    "transform-a-list": (_meta(lambda m: m.update(obs_transform=[1])), ["obs_transform"]),
    "meta-a-json-list": (_text("[1, 2, 3]"), ["not a gridnav-rl-policy"]),
    "meta-nested-100k-deep": (_text("[" * 100_000 + "]" * 100_000), ["nested deeper"]),
    "meta-empty": (_text(""), ["not a readable"]),
    "meta-not-utf8": (_text(b'{"format": "\xff"}'), ["not a readable"]),
    "meta-too-large": (_text(" " * (2**24 + 1)), ["larger than"]),
    "meta-missing": (lambda d: (d / META).unlink(), ["not a readable"]),
    "weights-missing": (lambda d: (d / WEIGHTS).unlink(), [WEIGHTS]),
    "weights-truncated": (_weights(lambda p: p.write_bytes(p.read_bytes()[:200])), [WEIGHTS]),
    "weights-pickled": (_weights(lambda p: p.write_bytes(pickle.dumps({"net.0.weight": np.zeros((16, 10))}))), [WEIGHTS]),
    "weights-nan": (_weights(_state(_nan)), [WEIGHTS, "NaN"]),
    "weights-float64": (_weights(_state(_double)), [WEIGHTS]),
    "weights-other-shapes": (_weights(_save_tensors({"net.0.weight": torch.zeros(32, 10)})), [WEIGHTS]),
    "weights-of-a-wider-net": (_weights(_save_tensors(PolicyNet(10, (32, 16), "tanh").state_dict())), [WEIGHTS]),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_a_tampered_policy_folder_is_refused_in_one_line(policy, tmp_path, capsys, case):
    refused_tampered(capsys, tmp_path, policy, *CASES[case], load=load_policy)


def test_the_untampered_folder_loads_and_scores(policy, tmp_path, capsys):
    """The fixture itself is valid: the refusals above come from the tampering alone."""
    from gridnav.app.cli import main

    net, meta = load_policy(policy)
    assert net.obs_dim == 10 and meta["info"] == {"algo": "ppo"}
    assert main(["evaluate", "--policy", str(policy), "--worlds", "3", "--json", str(tmp_path / "e.json")]) == 0


# ----------------------------------------------------------------------------- GRU folders

@pytest.fixture(scope="module")
def gru(tmp_path_factory):
    """A valid GRU folder (an untrained 8-unit GRU)."""
    from gridnav.models.gru import CONTINUOUS, STEP_FEATURES, GRUConfig, GRUModel, _net, save_gru

    torch.manual_seed(0)
    config = GRUConfig(hidden=8, embed=4)
    model = GRUModel(_net(len(STEP_FEATURES), config), np.zeros(len(CONTINUOUS)), np.ones(len(CONTINUOUS)), config)
    return save_gru(model, tmp_path_factory.mktemp("g") / "gru", {"dagger": {"iteration": 0}})


def _gru_manifest(edit):
    def apply(d):
        m = json.loads((d / "manifest.json").read_text())
        edit(m)
        (d / "manifest.json").write_text(json.dumps(m))
    return apply


def _gru_weights(edit):
    """Edit the GRU's tensors, then record the new file's sha256 (a tamperer who re-hashes)."""
    import hashlib

    from safetensors.numpy import load_file, save_file

    def apply(d):
        w = d / "gru.safetensors"
        arrays = load_file(str(w))
        edit(arrays)
        save_file(arrays, str(w))
        _gru_manifest(lambda m: m["sha256"].update({"gru.safetensors": hashlib.sha256(w.read_bytes()).hexdigest()}))(d)
    return apply


def _gru_truncate(d):
    import hashlib

    w = d / "gru.safetensors"
    w.write_bytes(w.read_bytes()[:300])
    _gru_manifest(lambda m: m["sha256"].update({"gru.safetensors": hashlib.sha256(w.read_bytes()).hexdigest()}))(d)


GRU_CASES = {  # id -> (tamper, words in the one line)
    "sha256-missing": (_gru_manifest(lambda m: m.pop("sha256")), ["sha256", "missing"]),
    "sha256-a-string": (_gru_manifest(lambda m: m.update(sha256="abc")), ["sha256"]),
    "sha256-of-other-bytes": (_gru_manifest(lambda m: m.update(sha256={"gru.safetensors": "0" * 64})), ["sha256"]),
    "config-unknown-key": (_gru_manifest(lambda m: m["config"].update(layers=3)), ["config"]),
    "config-hidden-10**7": (_gru_manifest(lambda m: m["config"].update(hidden=10**7)), ["config", "hidden"]),
    "config-hidden-not-the-weights": (_gru_manifest(lambda m: m["config"].update(hidden=16)), ["gru.safetensors"]),
    "config-a-list": (_gru_manifest(lambda m: m.update(config=[8, 4])), ["config"]),
    "step-features-other": (_gru_manifest(lambda m: m["step_features"].reverse()), ["step_features"]),
    "model-name-other": (_gru_manifest(lambda m: m.update(model_name="rf")), ["model_name"]),
    "train-config-a-list": (_gru_manifest(lambda m: m.update(train_config=[1])), ["train_config"]),
    "unknown-field": (_gru_manifest(lambda m: m.update(extra=True)), ["extra", "unknown"]),
    "manifest-a-json-list": (lambda d: (d / "manifest.json").write_text("[]"), ["not a GRU model"]),
    "manifest-nested-100k-deep": (lambda d: (d / "manifest.json").write_text("{\"a\":" * 100_000 + "1" + "}" * 100_000),
                                  ["nested deeper"]),
    "manifest-missing": (lambda d: (d / "manifest.json").unlink(), ["manifest.json"]),
    "weights-missing": (lambda d: (d / "gru.safetensors").unlink(), ["gru.safetensors"]),
    "weights-truncated-rehashed": (_gru_truncate, ["gru.safetensors"]),
    "weights-nan-rehashed": (_gru_weights(lambda a: a["head.weight"].__setitem__((0, 0), np.nan)), ["NaN"]),
    "input-scale-zero-rehashed": (_gru_weights(lambda a: a["input_scale"].__setitem__(0, 0.0)), ["zero input scale"]),
    "weights-float64-rehashed": (_gru_weights(lambda a: a.update({"head.bias": a["head.bias"].astype(np.float64)})),
                                 ["gru.safetensors"]),
    "weights-a-tensor-missing-rehashed": (_gru_weights(lambda a: a.pop("head.bias")), ["gru.safetensors"]),
}


@pytest.mark.parametrize("case", GRU_CASES, ids=list(GRU_CASES))
def test_a_tampered_gru_folder_is_refused_in_one_line(gru, tmp_path, capsys, case):
    from gridnav.models.gru import load_gru

    refused_tampered(capsys, tmp_path, gru, *GRU_CASES[case], load=load_gru)


def test_the_untampered_gru_folder_loads_and_scores(gru, tmp_path):
    from gridnav.app.cli import main
    from gridnav.models.gru import load_gru

    assert load_gru(gru).config.hidden == 8
    assert main(["evaluate", "--policy", str(gru), "--worlds", "3", "--json", str(tmp_path / "e.json")]) == 0


# ----------------------------------------------------------------------------- output ownership: demo, reproduce

def _tree(root) -> dict:
    """Every file under ``root`` (relative path -> bytes): what a refused or failed run must leave as it was."""
    from pathlib import Path

    root = Path(root)
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _left_over(parent) -> list[str]:
    """Staging folders or old copies left beside an output (``.NAME.PID.XXXXXXXX.part``)."""
    return sorted(p.name for p in parent.iterdir() if p.name.endswith(".part"))


OCCUPIED = {  # id -> what an --out folder already holds
    "another-demo": {"results.md": "| expert (grid) |", "models/rf-free/manifest.json": "{}"},
    "a-model": {"manifest.json": "{}", "model.skops": "x"},
    "a-dataset": {"d.parquet": "PAR1"},
    "a-hidden-file": {".notes": "mine"},
}


def _fill(folder, files: dict):
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    return folder


DEMO = ["demo", "--runs", 30, "--seed", 1, "--worlds", 4, "--episodes", 1, "--models", "nb"]


@pytest.mark.parametrize("case", OCCUPIED, ids=list(OCCUPIED))
def test_demo_refuses_a_folder_that_holds_files(tmp_path, capsys, case):
    """`demo --out D` owns D: a D holding anything (another run, a model, a dataset) is refused
    in one line before any work, D unchanged."""
    out = _fill(tmp_path / "D", OCCUPIED[case])
    before = _tree(out)
    refused(capsys, DEMO + ["--out", out], ["--out", "already holds files", "--force"], [out])
    assert _tree(out) == before and _left_over(tmp_path) == []


def test_demo_force_replaces_the_folder_whole(tmp_path, capsys):
    from gridnav.app.cli import main

    out = _fill(tmp_path / "D", OCCUPIED["a-model"])
    assert main([str(a) for a in DEMO + ["--out", out, "--force"]]) == 0
    stdout = capsys.readouterr().out
    assert not (out / "manifest.json").exists() and not (out / "model.skops").exists()
    assert (out / "results.md").is_file() and (out / "models" / "nb-free" / "manifest.json").is_file()
    assert f"  {out / 'results.md'}" in stdout and ".part" not in stdout  # the committed paths are printed
    assert _left_over(tmp_path) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["D"]


@pytest.mark.parametrize("forced", [False, True], ids=["new-folder", "forced-over-old"])
def test_an_interrupted_demo_leaves_nothing_that_loads(tmp_path, capsys, monkeypatch, forced):
    """Interrupted after its datasets and models were written: exit 130, nothing at --out (or,
    forced, the old folder exactly as it was), no staging folder left."""
    from gridnav.app import demo
    from gridnav.app.cli import main

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(demo, "_fidelity", interrupted)
    out = _fill(tmp_path / "D", OCCUPIED["another-demo"]) if forced else tmp_path / "D"
    before = _tree(out) if forced else None
    assert main([str(a) for a in DEMO + ["--out", out] + (["--force"] if forced else [])]) == 130
    assert (_tree(out) == before) if forced else not out.exists()
    assert _left_over(tmp_path) == []


REPRODUCE = ["reproduce", "table3", "--models", "nb", "--runs", 40, "--workers", 1]


@pytest.mark.parametrize("case", [c for c in OCCUPIED if c != "another-demo"] + ["a-demo-result"])
def test_reproduce_refuses_a_folder_of_another_kind(tmp_path, capsys, case):
    """`reproduce --out` holds only the tables' files (and other reports' folders): a model, a
    dataset or anyone's file there is refused in one line before any work, unless --force."""
    out = _fill(tmp_path / "R", OCCUPIED.get(case, {"results.md": "demo"}))
    before = _tree(out)
    refused(capsys, REPRODUCE + ["--out", out, "--data-dir", tmp_path / "data"],
            ["--out", "not this report's", "--force"], [out])
    assert _tree(out) == before and not (tmp_path / "data").exists()


def test_reproduce_keeps_other_reports_folders_merges_its_own_and_force_replaces_whole(tmp_path, capsys):
    from gridnav.app.cli import main
    from gridnav.experiments.reproduce import REPORT_FILES

    out = _fill(tmp_path / "R", {"eda/eda.md": "an EDA report", "table4.md": "an earlier table 4"})
    argv = [str(a) for a in REPRODUCE + ["--out", out, "--data-dir", tmp_path / "data"]]
    assert main(argv) == 0  # the documented layout: reports/ with reports/eda/ inside
    assert (out / "eda" / "eda.md").read_text() == "an EDA report" and (out / "table4.md").is_file()
    assert {p.name for p in out.iterdir()} == {"eda", "table4.md", "table3.md", "table3.csv", "table3.json", "table3.png"}
    assert main(argv) == 0  # a re-run over its own files
    (out / "model.skops").write_text("x")
    assert main(argv + ["--force"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == sorted(f for f in REPORT_FILES if f.startswith("table3"))
    assert _left_over(tmp_path) == []


@pytest.mark.parametrize("forced", [False, True], ids=["over-its-own-report", "forced-over-another-kind"])
def test_an_interrupted_reproduce_changes_nothing(tmp_path, capsys, monkeypatch, forced):
    """Interrupted while its report is written: exit 130, the folder exactly as it was (the
    earlier report, not half of a new one mixed in), nothing staged left."""
    from gridnav.app.cli import main
    from gridnav.experiments import table3

    out = _fill(tmp_path / "R", {"table3.md": "old", "table3.json": "{}"} | ({"manifest.json": "{}"} if forced else {}))
    before = _tree(out)

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(table3, "table3_chart", interrupted)  # after table3.json, before table3.md
    argv = REPRODUCE + ["--out", out, "--data-dir", tmp_path / "data"] + (["--force"] if forced else [])
    assert main([str(a) for a in argv]) == 130
    assert _tree(out) == before and _left_over(tmp_path) == [] and _left_over(out) == []


# ----------------------------------------------------------------------------- issue 25's examples not covered elsewhere

@pytest.fixture(scope="module")
def classifier(tmp_path_factory):
    """A valid classifier model folder (nb on dist+dir) and a small dataset to score."""
    from gridnav.dataset import DatasetConfig, generate_dataset, save_dataset
    from gridnav.features import feature_matrix
    from gridnav.models import fit_model, make_model, save_model

    root = tmp_path_factory.mktemp("clf")
    df = generate_dataset(DatasetConfig(runs=20, seed=2))
    save_dataset(df, root / "d.parquet")
    save_model(fit_model(make_model("nb"), feature_matrix(df, "dist+dir"), df["action"].to_numpy()), root / "nb",
               "dist+dir")
    return root


@pytest.mark.parametrize("text, words", [
    ("[1, 2, 3]", ["manifest.json"]),
    ("{\"a\":" * 100_000 + "1" + "}" * 100_000, ["manifest.json", "nested deeper"]),
    ("[" * 100_000 + "]" * 100_000, ["manifest.json", "nested deeper"]),
], ids=["a-json-list", "an-object-nested-100k-deep", "a-list-nested-100k-deep"])
def test_a_classifier_manifest_that_is_a_list_or_nested_100k_deep_is_one_line(classifier, tmp_path, capsys,
                                                                             text, words):
    """Issue 25: a manifest that is a JSON list gave AttributeError, one nested 100k deep a RecursionError."""
    folder = tmp_path / "nb"
    shutil.copytree(classifier / "nb", folder)
    (folder / "manifest.json").write_text(text)
    refused(capsys, ["score", "--model", folder, "--data", classifier / "d.parquet"], words, [folder, classifier])


@pytest.mark.parametrize("value", ["1e-300", "0", "-1", "nan"])
def test_fidelity_dt_below_its_stated_range_is_one_line(tmp_path, capsys, value):
    """Issue 25: `fidelity --dt 1e-300` (its range then (0, 10]) ran without bound; dt >= 10^-4 now."""
    out = tmp_path / "f"
    line = refused(capsys, ["fidelity", "--preset", "paper-3k", "--runs", 5, "--dt", value, "--out", out], ["--dt"],
                   [], [out])
    assert "0.0001" in line or "1e-04" in line, line


# ----------------------------------------------------------------------------- egomap folders

@pytest.fixture(scope="module")
def egomap(tmp_path_factory):
    """A DAgger folder whose model observes the robot's own map (feature set egomap)."""
    from gridnav.app.cli import main

    root = tmp_path_factory.mktemp("ego")
    assert main(["dagger", "--model", "nb", "--features", "egomap", "--iterations", "0", "--runs", "12",
                 "--eval-worlds", "3", "--out", str(root / "d")]) == 0
    return root / "d"


def _ego_forge(edit):
    from test_bad_input import _forge

    return lambda d: _forge(d / "iteration_0", edit)


def _ego_columns(m):  # the map cells dropped from the columns, the count kept consistent
    m["feature_names"] = [c for c in m["feature_names"] if not c.startswith("map_free")]
    m["n_features"] = len(m["feature_names"])


EGO_CASES = {  # id -> (tamper, words); every manifest edit re-signed, so only the field checks can catch it
    "map-columns-dropped": (_ego_forge(_ego_columns), ["'feature_names'"]),
    "n-features-of-another-set": (_ego_forge(lambda m: m.update(n_features=11)), ["'n_features'"]),
    "feature-set-renamed-to-dist-dir": (_ego_forge(lambda m: m.update(feature_set="dist+dir-sincos")),
                                        ["'feature_names'", "dist+dir-sincos"]),
    "renamed-with-its-columns": (_ego_forge(lambda m: m.update(feature_set="dist+dir-sincos",
                                                               feature_names=feature_columns("dist+dir-sincos"),
                                                               n_features=len(feature_columns("dist+dir-sincos")))),
                                 ["'n_features'", "weights take"]),
    "map-columns-reordered": (_ego_forge(lambda m: m["feature_names"].insert(11, m["feature_names"].pop(12))),
                              ["'feature_names'"]),
    "weights-truncated": (lambda d: (d / "iteration_0" / "model.skops").write_bytes(
        (d / "iteration_0" / "model.skops").read_bytes()[:500]), ["model.skops"]),
    "weights-gone": (lambda d: (d / "iteration_0" / "model.skops").unlink(), ["model.skops"]),
}


@pytest.mark.parametrize("case", EGO_CASES, ids=list(EGO_CASES))
def test_a_tampered_egomap_folder_is_refused_in_one_line(egomap, tmp_path, capsys, case):
    refused_tampered(capsys, tmp_path, egomap, *EGO_CASES[case])


def test_the_untampered_egomap_folder_loads_as_a_map_policy_and_scores(egomap, tmp_path, capsys):
    from gridnav.app.args import load_policy as load_cli_policy
    from gridnav.app.cli import main
    from gridnav.mapfeatures import MapFeaturePolicy

    assert isinstance(load_cli_policy(str(egomap)), MapFeaturePolicy)
    assert main(["evaluate", "--policy", str(egomap), "--worlds", "3", "--json", str(tmp_path / "e.json")]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["episodes"] == 3
