"""gridnav.eda: the label-conflict analysis on hand-built tables (exact percentages), run-level
statistics, LDA separability, the report files, and `gridnav eda`."""

import json

import numpy as np
import pandas as pd
import pytest

from gridnav import DatasetConfig, generate_dataset, save_dataset
from gridnav.app.cli import main
from gridnav.experiments.eda import conflict_analysis, conflicts, lda_separability, quartile_bins, run_statistics
from gridnav.errors import DatasetError
from gridnav.features import SENSORS


@pytest.fixture(scope="module")
def df():
    return generate_dataset(DatasetConfig(runs=150, seed=2))


def _table(rows):
    """rows: (sensor_0, goal_direction, action, optimal mask); the other sensors are constant."""
    t = pd.DataFrame(rows, columns=["sensor_0", "goal_direction", "action", "optimal_actions"])
    for c in SENSORS[1:]:
        t[c] = 3
    t["distance_to_goal"] = 5.0
    t["run_id"] = np.arange(len(t)) // 2
    return t


def test_conflicts_split_into_ties_and_contradictions():
    keys = pd.DataFrame({"p": ["a", "a", "b", "b", "c", "c", "d", "e", "e", "e"]})
    action = [0, 0, 0, 1, 0, 2, 5, 3, 4, 3]
    masks = [0b1, 0b1,            # a: one label, no conflict
             0b11, 0b11,          # b: labels 0 and 1, both optimal for both rows -> tie
             0b1, 0b100,          # c: labels 0 and 2, each optimal only for its own row -> contradiction
             0b100000,            # d: a single row
             0b11000, 0b11000, 0b01000]  # e: labels 3, 4; row 3 has only move 3 optimal -> contradiction
    c = conflicts(keys, action, masks)
    assert c == {"patterns": 5, "conflicting": 3, "conflicting_share": 3 / 5, "ties": 1, "contradictions": 2,
                 "tie_share_of_conflicts": 1 / 3, "rows": 10, "rows_in_conflicting_patterns": 7,
                 "rows_in_conflicting_share": 7 / 10}


def test_quartile_conflicts_the_papers_way_on_a_hand_built_table():
    # sensor_0 = 0..7 -> quartile bins 0,0,1,1,2,2,3,3; goal_direction splits each pair in two bins
    rows = [(0, 0.1, 0, 0b11), (1, 3.5, 1, 0b11),     # bin 0: labels 0/1, a tie without direction
            (2, 0.1, 2, 0b100), (3, 3.5, 6, 0b1000000),  # bin 1: 2/6, a contradiction
            (4, 0.2, 4, 0b10000), (5, 0.3, 4, 0b10000),  # bin 2: one label
            (6, 3.5, 5, 0b100000), (7, 3.6, 5, 0b100000)]  # bin 3: one label
    res = conflict_analysis(_table(rows))
    q = res["quartile"]
    assert list(quartile_bins(np.arange(8))) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert (q["sensors"]["patterns"], q["sensors"]["conflicting"]) == (4, 2)
    assert q["sensors"]["conflicting_share"] == 0.5
    assert (q["sensors"]["ties"], q["sensors"]["contradictions"]) == (1, 1)
    # goal_direction quartiles: [0.1, 0.1, 0.2, 0.3 | 3.5, 3.5, 3.5, 3.6] separate the conflicting pairs
    assert q["sensors+goal_direction"]["conflicting"] == 0 and q["sensors+goal_direction"]["patterns"] == 7
    # exact values: every row is its own pattern
    assert res["exact"]["sensors"]["conflicting"] == 0 and res["exact"]["dist+dir"]["patterns"] == 8
    assert res["paper"] == {"sensors": 0.317, "sensors+goal_direction": 0.088}


def test_quartile_bins_of_a_constant_column_are_one_bin():
    assert list(quartile_bins([3, 3, 3])) == [0, 0, 0]
    assert list(quartile_bins([0, 0, 0, 1, 2, 3, 4, 5])) == [0, 0, 0, 0, 1, 1, 2, 2]  # duplicate edges dropped


def test_binning_makes_conflicts_that_exact_values_do_not(df):
    res = conflict_analysis(df)
    q, e = res["quartile"], res["exact"]
    assert q["sensors"]["conflicting_share"] > q["sensors+goal_direction"]["conflicting_share"]
    assert q["sensors"]["conflicting_share"] > e["sensors"]["conflicting_share"]
    for c in list(q.values()) + list(e.values()):
        assert c["ties"] + c["contradictions"] == c["conflicting"]


def test_run_statistics_are_per_run_means(df):
    means = run_statistics(df)
    assert len(means) == 150 and list(means.columns) == SENSORS
    r = df[df["run_id"] == 7]
    assert means.loc[7, "sensor_3"] == pytest.approx(r["sensor_3"].mean())


def test_goal_direction_separates_the_actions(df):
    no, yes = lda_separability(df, "dist"), lda_separability(df, "dist+dir-sincos")
    assert yes["heldout_accuracy"] > no["heldout_accuracy"] + 0.2
    assert yes["dominant_feature"].startswith("goal_direction")


def test_eda_needs_its_columns(df):
    with pytest.raises(DatasetError, match="missing columns needed for the analysis: optimal_actions"):
        conflict_analysis(df.drop(columns=["optimal_actions"]))


def test_cli_eda_writes_the_report(df, tmp_path, capsys):
    path = save_dataset(df, tmp_path / "d.parquet")
    rc = main(["eda", "--data", str(path), "--out", str(tmp_path / "eda")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "paper 31.7%" in out and "eda.md" in out
    names = sorted(p.name for p in (tmp_path / "eda").iterdir())
    assert names == ["eda.json", "eda.md", "fig1_distributions.png", "fig2_run_means.png",
                     "fig3_lda_without_direction.png", "fig4_lda_with_direction.png"]
    md = (tmp_path / "eda" / "eda.md").read_text()
    for n in names:
        if n.endswith(".png"):
            assert f"]({n})" in md
            assert (tmp_path / "eda" / n).read_bytes()[:4] == b"\x89PNG"
    numbers = json.loads((tmp_path / "eda" / "eda.json").read_text())
    assert numbers["rows"] == len(df) and numbers["runs"] == 150
    assert numbers["conflicts"] == json.loads(json.dumps(conflict_analysis(df)))
    assert "paper 31.7%" in md and "| quartile-binned sensors |" in md


def test_cli_eda_bad_input(df, tmp_path, capsys):
    df.drop(columns=["optimal_actions"]).to_parquet(tmp_path / "bad.parquet")
    rc = main(["eda", "--data", str(tmp_path / "bad.parquet"), "--out", str(tmp_path / "r2")])
    out, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "optimal_actions" in err and "Traceback" not in err
    assert not (tmp_path / "r2").exists()
    rc = main(["eda", "--data", str(tmp_path / "missing.parquet"), "--out", str(tmp_path / "r3")])
    assert rc == 2 and "no such file" in capsys.readouterr().err


def test_a_report_that_fails_half_way_leaves_the_folder_as_it_was(df, tmp_path, monkeypatch):
    """The figures and tables appear together (gridnav.files.file_set) or not at all: a failure
    after two figures were drawn leaves the earlier report and a user's own file untouched."""
    import gridnav.experiments.eda as eda

    out = tmp_path / "eda"
    out.mkdir()
    (out / "eda.md").write_text("the earlier report")
    (out / "notes.txt").write_text("mine")

    def fails(*args, **kwargs):
        raise RuntimeError("the LDA figure failed")

    monkeypatch.setattr(eda, "figure_lda", fails)
    with pytest.raises(RuntimeError, match="LDA figure"):
        eda.eda_report(df, out)
    assert sorted(p.name for p in out.iterdir()) == ["eda.md", "notes.txt"]  # nothing hidden left either
    assert (out / "eda.md").read_text() == "the earlier report"
    monkeypatch.undo()
    res = eda.eda_report(df, out)
    assert sorted(p.name for p in out.iterdir()) == ["eda.json", "eda.md", "fig1_distributions.png", "fig2_run_means.png",
                                                     "fig3_lda_without_direction.png", "fig4_lda_with_direction.png",
                                                     "notes.txt"]
    assert res["paths"]["md"] == out / "eda.md" and "Exploratory analysis" in (out / "eda.md").read_text()
