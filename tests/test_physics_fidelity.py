"""physics.fidelity, the `gridnav fidelity` command and examples/physics_fidelity.py.

The exact figures come from the hand-built SQUEEZE world:

    ..G      free path (0,0) E (1,0) NE (2,1) N (2,2): the NE move squeezes past blocked (1,1)
    ##.      no-corner-cut path (0,0) E (1,0) E (2,0) N (2,1) N (2,2)
    S..

Labelled states (the free path without the goal): (0,0), (1,0), (2,1). Grid readings
N NE E SE S SW W NW: (0,0) 0 0 2 0 0 0 0 0; (1,0) 0 1 1 0 0 0 1 0; (2,1) 1 0 0 0 1 1 0 1.
Physics at the centres: every axis ray agrees; three diagonal rays touch a corner of blocked
(1,1) first and read 0: NE from (1,0), SW and NW from (2,1). So 12/12 axis and 9/12 diagonal.
"""

from __future__ import annotations

import json
from dataclasses import replace
import math
import runpy
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gridnav import ConfigError, DatasetConfig, DatasetError, GridWorld, WorldConfig, generate_dataset
from gridnav.app.cli import main
import physics
from gridnav.experiments.fidelity import FidelityConfig, run_fidelity, compute_fidelity, dataset_episodes, world_episode, write_report
from physics import PhysicsConfig

ROOT = Path(__file__).resolve().parents[1]
SQUEEZE = "..G\n##.\nS..\n"
SMALL = DatasetConfig(runs=4, world=WorldConfig(size=10, min_start_goal_distance=5.0), seed=3)


def squeeze_result(samples_per_move=0, **physics_kw):
    ep = world_episode(GridWorld.from_ascii(SQUEEZE))
    cfg = FidelityConfig(physics=PhysicsConfig(**physics_kw), samples_per_move=samples_per_move, seed=1)
    return compute_fidelity([ep], cfg)


def test_episode_of_a_map():
    ep = world_episode(GridWorld.from_ascii(SQUEEZE))
    assert ep.cells.tolist() == [[0, 0], [1, 0], [2, 1]]
    assert ep.actions.tolist() == [2, 1, 0]
    assert ep.sensors.tolist() == [[0, 0, 2, 0, 0, 0, 0, 0], [0, 1, 1, 0, 0, 0, 1, 0], [1, 0, 0, 0, 1, 1, 0, 1]]
    assert ep.path == [(0, 0), (1, 0), (2, 1), (2, 2)]


def test_exact_figures_on_the_squeeze_world():
    s = squeeze_result().summary()
    assert (s["runs"], s["states"], s["trajectory_samples"]) == (1, 3, 0)
    assert s["axis_agreement"] == 1.0
    assert s["diagonal_agreement"] == 9 / 12
    assert s["agreement"]["states"]["NE"]["agreement"] == 2 / 3
    assert s["agreement"]["states"]["diagonal"]["mean_abs_diff"] == 3 / 12  # three rays read 0 instead of 1
    assert s["causes"]["states"]["diagonal"] == {"corner graze": 3, "off-centre": 0, "range": 0,
                                                 "ray thickness": 0, "noise": 0, "other": 0}
    assert sum(s["causes"]["states"]["axis"].values()) == 0
    assert math.isnan(s["trajectory_axis_agreement"])
    conf = np.array(s["confusion"]["states"]["diagonal"])
    assert conf[1, 0] == 3 and conf[0, 0] == 9 and conf.sum() == 12
    assert s["expert_completion"] == {"free": 0.0, "no-corner-cut": 1.0}
    assert s["expert"]["free"] == {"episodes": 1, "completed": 0, "no_path": 0, "moves": 2, "collisions": 1,
                                   "timeouts": 0, "squeeze_collisions": 1, "unexpected": 0}
    assert s["expert"]["no-corner-cut"]["completed"] == 1 and s["expert"]["no-corner-cut"]["moves"] == 4
    assert s["labels"] == {"rows": 3, "changed": 1, "illegal": 1, "path_rows_changed": 1, "runs": 1,
                           "runs_path_changed": 1, "runs_no_path_no_corner_cut": 0, "changed_fraction": 1 / 3}
    assert s["labels_changed"] == 1


def test_dynamics_figures_on_the_squeeze_world():
    d = squeeze_result().summary()["dynamics"]
    cfg = PhysicsConfig()
    free, nc = d["free"], d["no-corner-cut"]
    # free: E arrives, the NE squeeze collides (one contact); the replay stops there
    assert (free["episodes"], free["success"], free["spl"], free["moves_arrived"]) == (1, 0.0, 0.0, 1)
    assert free["contacts_per_episode"] == 1.0
    # no-corner-cut: four axis moves, no contact; SPL = 4 / travelled, travelled a little over 4
    assert (nc["episodes"], nc["success"], nc["moves_arrived"], nc["contacts_per_episode"]) == (1, 1.0, 4, 0.0)
    assert 0.97 < nc["spl"] <= 1.0
    assert math.isnan(nc["time_per_move_diagonal"])
    for e in (free, nc):
        assert e["time_per_move_axis"] >= 1.0 / cfg.max_speed  # accelerate, cruise, brake, settle
        assert 0.0 <= e["overshoot_mean"] <= e["overshoot_max"] < 0.05
        assert 0.0 <= e["settle_error_mean"] <= e["settle_error_max"] <= cfg.settle_tolerance


def test_trajectory_samples():
    r = squeeze_result(samples_per_move=1)
    # one point per arrived move: 1 of the free replay (it stops at the squeeze) + 4 no-corner-cut
    assert len(r.grid["trajectory"]) == 5
    s = r.summary()
    c = s["causes"]["trajectory"]
    assert all(v == 0 for kind in c.values() for k, v in kind.items() if k != "off-centre")
    assert sum(c["axis"].values()) + sum(c["diagonal"].values()) == int(np.sum(r.grid["trajectory"] != r.physics["trajectory"]))
    many = squeeze_result(samples_per_move=100)  # every interior control-period centre, once
    pw = physics.PhysicsWorld(GridWorld.from_ascii(SQUEEZE))
    arrived = [o for rule in ("free", "no-corner-cut") for o in physics.expert_replay(pw, rule).outcomes
               if o.status == "arrived"]
    assert len(arrived) == 5 and all(len(o.trajectory) > 10 for o in arrived)
    assert len(many.grid["trajectory"]) == sum(len(o.trajectory) - 2 for o in arrived)


def test_causes_range_thickness_noise():
    s = squeeze_result(sensor_range=1.0).summary()
    # axis rays with grid >= 1 read at most 0.5: E at (0,0); E and W at (1,0); N and S at (2,1)
    assert s["causes"]["states"]["axis"]["range"] == 5 and s["axis_agreement"] == 7 / 12
    assert s["causes"]["states"]["diagonal"]["corner graze"] == 3 and s["causes"]["states"]["diagonal"]["range"] == 0

    s = squeeze_result(ray_radius=0.1).summary()
    assert s["causes"]["states"]["axis"]["ray thickness"] == 12
    assert s["causes"]["states"]["diagonal"] == {"corner graze": 3, "off-centre": 0, "range": 0,
                                                 "ray thickness": 9, "noise": 0, "other": 0}

    a = squeeze_result(samples_per_move=1, sensor_noise_std=0.05)
    b = squeeze_result(samples_per_move=1, sensor_noise_std=0.05)
    for key in ("states", "trajectory"):
        assert np.array_equal(a.physics[key], b.physics[key])  # same seed, same draws
    s = a.summary()
    assert s["causes"]["states"]["axis"]["noise"] == 12 and s["causes"]["states"]["diagonal"]["corner graze"] == 3


def test_dataset_source_and_progress(tmp_path, capsys):
    calls = []
    result = run_fidelity(SMALL, FidelityConfig(), progress=lambda d, t: calls.append((d, t)))
    assert calls == [(1, 4), (2, 4), (3, 4), (4, 4)]
    df = generate_dataset(SMALL)
    s = result.summary()
    assert s["runs"] == 4 and s["states"] == len(df) and s["labels"]["rows"] == len(df)
    assert s["axis_agreement"] == 1.0 and s["causes"]["states"]["axis"]["other"] == 0
    assert s["expert"]["free"]["unexpected"] == 0 and s["expert"]["no-corner-cut"]["unexpected"] == 0
    assert s["expert_completion"]["no-corner-cut"] == 1.0
    dyn = s["dynamics"]["no-corner-cut"]
    assert dyn["success"] == 1.0 and dyn["contacts_per_episode"] == 0.0 and dyn["episodes"] == 4
    assert 0.9 < dyn["spl"] <= 1.0 and dyn["time_per_move_diagonal"] > dyn["time_per_move_axis"] > 0

    paths = write_report(result, tmp_path / "rep", tmp_path / "x" / "s.json")
    assert "## Dynamics of the expert in physics" in (tmp_path / "rep" / "report.md").read_text()
    fig = pd.read_csv(tmp_path / "rep" / "figures.csv")
    assert set(fig[fig.section == "dynamics"].metric) >= {"spl", "success", "overshoot_max", "contacts_per_episode"}
    names = sorted(p.name for p in paths)
    assert names == sorted(["report.md", "figures.csv", "confusion.csv", "fidelity.json", "agreement.png",
                            "causes.png", "confusion.png", "expert.png", "s.json"])
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    j = json.loads((tmp_path / "x" / "s.json").read_text())
    assert {"axis_agreement", "diagonal_agreement", "expert_completion"} <= set(j)
    assert set(j["expert_completion"]) == {"free", "no-corner-cut"}
    assert j == json.loads((tmp_path / "rep" / "fidelity.json").read_text())
    fig = pd.read_csv(tmp_path / "rep" / "figures.csv")
    row = fig[(fig.section == "sensor") & (fig.samples == "states") & (fig.group == "axis") & (fig.metric == "agreement")]
    assert float(row.value.iloc[0]) == 1.0
    assert "# Grid vs physics fidelity" in (tmp_path / "rep" / "report.md").read_text()
    assert not list((tmp_path / "rep").glob("*.part"))
    assert capsys.readouterr() == ("", "")  # library code prints nothing


def test_dataset_mismatch_and_missing_config(tmp_path):
    df = generate_dataset(SMALL)
    bad = df.copy()
    bad.loc[0, "sensor_2"] += 1
    with pytest.raises(DatasetError, match="does not match"):
        list(dataset_episodes(bad, SMALL))
    df.attrs.clear()  # as read from CSV: no generating config
    with pytest.raises(DatasetError, match="no generating config"):
        list(dataset_episodes(df))
    for field, kw in (("samples_per_move", {"samples_per_move": -1}), ("physics", {"physics": {}}),
                      ("max_reading", {"max_reading": 0})):
        with pytest.raises(ConfigError, match=f"^{field}: "):
            FidelityConfig(**kw)


# ----------------------------------------------------------------------------- CLI

def test_cli_fidelity_on_a_map(tmp_path, capsys):
    m = tmp_path / "squeeze.txt"
    m.write_text(SQUEEZE)
    out, js = tmp_path / "rep", tmp_path / "f.json"
    assert main(["fidelity", "--map", str(m), "--out", str(out), "--json", str(js), "--samples-per-move", "0",
                 "--closed-loop-worlds", "0"]) == 0
    j = json.loads(js.read_text())
    assert j["axis_agreement"] == 1.0 and j["diagonal_agreement"] == 0.75
    assert j["expert_completion"] == {"free": 0.0, "no-corner-cut": 1.0}
    assert j["trajectory_axis_agreement"] is None  # no samples: NaN is written as null
    assert j["closed_loop"] is None and "## Closed loop" not in (out / "report.md").read_text()
    text = capsys.readouterr().out
    assert "diagonal 75.00%" in text and "free 0.00%, no-corner-cut 100.00%" in text


def test_cli_fidelity_on_a_preset(tmp_path, capsys):
    out, js = tmp_path / "rep", tmp_path / "f.json"
    rc = main(["fidelity", "--preset", "paper-3k", "--runs", "3", "--out", str(out), "--json", str(js),
               "--noise", "0.01", "--closed-loop-worlds", "4", "--closed-loop-runs", "20", "--closed-loop-models", "rf"])
    assert rc == 0
    j = json.loads(js.read_text())
    assert j["runs"] == 3 and j["physics"]["sensor_noise_std"] == 0.01
    assert j["source"]["config"]["runs"] == 3 and j["source"]["config"]["world"]["size"] == 20
    cl = j["closed_loop"]
    assert cl["config"]["worlds"] == 4 and cl["config"]["train_runs"] == 20
    assert cl["config"]["sensor_noise_std"] == 0.01  # --noise reaches the physics+noise setting
    assert list(cl["policies"]) == ["expert", "rf"]
    assert set(cl["policies"]["rf"]) == {"grid", "physics", "physics+noise"}
    assert cl["policies"]["expert"]["physics"]["success_rate"] == 1.0
    report = (out / "report.md").read_text()
    assert "## Closed loop: policies trained on the grid, run in dynamic physics" in report
    assert "| rf | " in report
    figures = pd.read_csv(out / "figures.csv")
    rows = figures[(figures.section == "closed loop") & (figures.group == "rf") & (figures.metric == "episodes")]
    assert sorted(rows.samples) == ["grid", "physics", "physics+noise"] and set(rows.value.astype(int)) == {4}
    assert "closed loop rf: success grid" in capsys.readouterr().out


def test_closed_loop_study_on_the_three_settings():
    from gridnav.evaluate import EvalConfig, ExpertPolicy, evaluate
    from gridnav.experiments.fidelity_loop import ClosedLoopConfig, closed_loop_study

    wc = WorldConfig(size=10, min_start_goal_distance=5.0)
    cfg = ClosedLoopConfig(models=("rf",), train_runs=15, worlds=6)
    r = closed_loop_study(cfg, PhysicsConfig(sensor_noise_std=0.2), wc, seed=5)
    assert r["train_rows"] > 15 and list(r["policies"]) == ["expert", "rf"]
    for setting in ("grid", "physics", "physics+noise"):
        assert r["policies"]["expert"][setting] == {"episodes": 6, "success_rate": 1.0, "spl": 1.0,
                                                    "collision_rate": 0.0}
    # the physics column is the noiseless world, whatever noise the study's config carries
    ref, _ = evaluate(ExpertPolicy(), replace(wc, diagonal="no-corner-cut"), 6, 5,
                      EvalConfig(backend="physics", diagonal="no-corner-cut", options=PhysicsConfig()))
    assert ref["success_rate"] == r["policies"]["expert"]["physics"]["success_rate"]
    noisy = cfg.noisy(PhysicsConfig())
    assert (noisy.sensor_noise_std, noisy.speed_noise_std, noisy.heading_noise_std) == (0.05, 0.1, 0.05)
    assert cfg.quiet(noisy) == PhysicsConfig()
    rf = r["policies"]["rf"]
    for setting in rf.values():  # every episode ends one way: the rates add up to at most 1, success >= SPL
        assert setting["success_rate"] + setting["collision_rate"] <= 1.0 + 1e-12
        assert setting["spl"] <= setting["success_rate"] + 1e-12
    again = closed_loop_study(cfg, PhysicsConfig(sensor_noise_std=0.2), wc, seed=5)
    assert again == r  # seeded: the same table


@pytest.mark.parametrize("kw, field", [({"models": ("nope",)}, "model"), ({"worlds": 0}, "worlds"),
                                       ({"train_runs": 0}, "train_runs"), ({"speed_noise_std": -1.0}, "speed_noise_std"),
                                       ({"models": "rf"}, "models")])
def test_closed_loop_config_rejects(kw, field):
    from gridnav.experiments.fidelity_loop import ClosedLoopConfig

    with pytest.raises(ConfigError, match=field):
        ClosedLoopConfig(**kw)


def test_cli_fidelity_help_shows_physics_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["fidelity", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    c = PhysicsConfig()
    for flag, value in (("--dt", c.dt), ("--substeps", c.substeps), ("--mass", c.mass), ("--friction", c.friction),
                        ("--max-accel", c.max_accel), ("--settle-tolerance", c.settle_tolerance),
                        ("--speed-noise", c.speed_noise_std), ("--heading-noise", c.heading_noise_std),
                        ("--speed", c.max_speed)):
        seg = text.split(f" {flag} {flag[2:].upper().replace('-', '_')} ")[1]
        assert f"(default {value})" in seg.split(" --")[0], flag
    assert "slop*substeps/dt" in text


BAD_MAPS = {"ragged": "S..\n..\n..G\n", "unknown": "S.x\n...\n..G\n", "no-start": "...\n...\n..G\n",
            "no-goal": "S..\n...\n...\n", "no-path": "S#.\n##.\n..G\n"}


@pytest.mark.parametrize("case, args, needle", [
    *[(f"map-{k}", None, k) for k in BAD_MAPS],
    ("radius-high", ["--agent-radius", "0.5"], "agent_radius"),
    ("radius-zero", ["--agent-radius", "0"], "agent_radius"),
    ("dt", ["--dt", "0"], "dt"),
    ("substeps", ["--substeps", "0"], "substeps"),
    ("noise", ["--noise", "-0.1"], "sensor_noise_std"),
    ("speed", ["--speed", "50"], "max_speed"),
    ("mass", ["--mass", "0"], "mass"),
    ("heading-noise", ["--heading-noise", "-1"], "heading_noise_std"),
    ("loop-worlds", ["--closed-loop-worlds", "-1"], "--closed-loop-worlds"),
    ("loop-models", ["--closed-loop-models", "nope"], "nope"),
    ("preset", ["--preset", "paper-1m"], "preset"),
    ("runs-with-map", ["--runs", "3"], "--runs"),
    ("missing-map", ["--map", "nope.txt"], "--map"),
    ("no-source", [], "one of --preset, --data"),
])
def test_cli_fidelity_bad_input(tmp_path, capsys, case, args, needle):
    out, js = tmp_path / "rep", tmp_path / "f.json"
    argv = ["fidelity", "--out", str(out), "--json", str(js)]
    if case.startswith("map-"):
        m = tmp_path / "bad.txt"
        m.write_text(BAD_MAPS[case[4:]])
        argv += ["--map", str(m)]
    elif case in ("radius-high", "radius-zero", "dt", "substeps", "noise", "speed", "runs-with-map", "mass",
                  "heading-noise", "loop-worlds", "loop-models"):
        m = tmp_path / "ok.txt"
        m.write_text(SQUEEZE)
        argv += ["--map", str(m)] + args
    elif case == "missing-map":
        argv += ["--map", str(tmp_path / "nope.txt")]
    else:
        argv += args
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gridnav: error: ") and "Traceback" not in err
    assert needle.replace("no-start", "S").replace("no-goal", "G").replace("no-path", "no path").replace(
        "unknown", "unknown character") in err
    assert not out.exists() and not js.exists()  # no partial output


# ----------------------------------------------------------------------------- example

def test_example_runs_headless(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["physics_fidelity.py", "--runs", "2", "--out", str(tmp_path / "ex")])
    runpy.run_path(str(ROOT / "examples" / "physics_fidelity.py"), run_name="__main__")
    text = capsys.readouterr().out
    assert "no-corner-cut expert: all" in text and "free expert: move" in text
    assert "touches a blocked corner first" in text
    assert (tmp_path / "ex" / "report.md").exists()
    assert json.loads((tmp_path / "ex" / "fidelity.json").read_text())["runs"] == 2


def test_cli_fidelity_out_below_a_file(tmp_path, capsys):
    m = tmp_path / "ok.txt"
    m.write_text(SQUEEZE)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv in (["--out", str(blocker / "rep")], ["--out", str(tmp_path / "rep"), "--json", str(blocker / "f.json")],
                 ["--out", str(blocker)]):
        assert main(["fidelity", "--map", str(m), *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("gridnav: error: --")
    assert not (tmp_path / "rep").exists() and blocker.read_text() == "x"


def test_drive_example_slides_along_the_wall(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["physics_drive.py", "--seconds", "1"])
    runpy.run_path(str(ROOT / "examples" / "physics_drive.py"), run_name="__main__")
    text = capsys.readouterr().out
    slid = float(text.split("slid ")[1].split(" cells east")[0])
    gap = float(text.split("gap to the face ")[1].split(" ")[0])
    assert slid > 1.0  # pushed north-east into the wall, it moved east
    assert -0.03 <= gap < 0.01  # resting on the wall's face, overlapping it by at most the slop
    assert "contacts reported by pymunk: 1, the first at (" in text
