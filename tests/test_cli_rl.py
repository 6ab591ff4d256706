"""`gridnav rl`: bad input is one line on stderr with exit 2 and writes nothing; a tiny run
writes the policy, the curve and its plot, and `gridnav evaluate --policy DIR` runs it."""

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from gridnav.app.cli import main  # noqa: E402


def _err(capsys):
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("gridnav: error:")
    return err


@pytest.mark.parametrize("argv,needle", [
    (["--algo", "a2c"], "algo"),
    (["--algo", "dqn", "--env", "gridnav/PhysicsNavContinuous-v0"], "Box"),
    (["--algo", "sac", "--env", "gridnav/GridNav-v0"], "Discrete"),
    (["--algo", "ppo", "--env", "gridnav/PhysicsNav-v0", "--walls", "-1"], "wall"),
    (["--env", "gridnav/Nope-v0"], "env"),
    (["--steps", "0"], "--steps"),
    (["--steps", "ten"], "--steps"),
    (["--seed", "-1"], "seed"),
    (["--walls", "-2"], "wall"),
    (["--rays", "12"], "--rays"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "pol"
    assert main(["rl", "--out", str(out), "--steps", "64", *argv]) == 2
    assert needle in _err(capsys)
    assert list(tmp_path.iterdir()) == []


def test_out_that_is_a_file_or_a_foreign_folder_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["rl", "--steps", "64", "--out", str(f)]) == 2
    assert "not a folder" in _err(capsys)
    assert main(["rl", "--steps", "64", "--out", str(f / "sub")]) == 2
    assert "is a file" in _err(capsys)
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("keep")
    assert main(["rl", "--steps", "64", "--out", str(d)]) == 2
    assert "refusing" in _err(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "mine"] and (d / "notes.txt").read_text() == "keep"


def test_tiny_run_writes_policy_and_curve_then_evaluates(tmp_path, capsys):
    out = tmp_path / "ppo"
    assert main(["rl", "--algo", "ppo", "--steps", "2048", "--seed", "1", "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["steps"] == 2048 and line["algo"] == "ppo"
    names = sorted(p.name for p in out.iterdir())
    assert names == ["curve.csv", "curve.json", "curve.png", "policy.json", "policy.safetensors"]
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    curve = json.loads((out / "curve.json").read_text())
    rows = (out / "curve.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == len(curve["returns"]) > 10
    meta = json.loads((out / "policy.json").read_text())
    assert meta["format"] == "gridnav-rl-policy" and meta["info"]["config"]["steps"] == 2048
    js = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", str(out), "--worlds", "20", "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "rl-ppo" in text
    record = json.loads(js.read_text())
    assert record["episodes"] == 20
    # --features must match what the policy observes
    assert main(["evaluate", "--policy", str(out), "--worlds", "5", "--features", "dist"]) == 2
    assert "observes" in _err(capsys)
    # a rerun replaces the policy in place (the folder holds a gridnav RL policy)
    assert main(["rl", "--algo", "dqn", "--steps", "1024", "--out", str(out)]) == 0
    assert json.loads((out / "policy.json").read_text())["info"]["algo"] == "dqn"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json", "ppo"]


def test_sac_is_scored_on_the_physics_backend_only_and_ppo_on_it_too(tmp_path, capsys):
    sac = tmp_path / "sac"
    assert main(["rl", "--algo", "sac", "--steps", "400", "--out", str(sac)]) == 0  # default env: the continuous one
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["env"] == "gridnav/PhysicsNavContinuous-v0" and line["algo"] == "sac"
    meta = json.loads((sac / "policy.json").read_text())
    assert meta["kind"] == "box" and meta["squash"] == "tanh" and meta["env"] == line["env"]
    assert meta["env_kwargs"]["observe_velocity"] and meta["obs_dim"] == 20  # 16 rays, the goal, the velocity
    assert main(["evaluate", "--policy", str(sac), "--worlds", "5"]) == 2  # the grid backend takes the 8 moves
    err = _err(capsys)
    assert "velocity-command" in err and "--backend" in err
    js = tmp_path / "sac.json"
    assert main(["evaluate", "--policy", str(sac), "--worlds", "5", "--backend", "physics", "--json", str(js)]) == 0
    capsys.readouterr()
    rec = json.loads(js.read_text())
    assert rec["episodes"] == 5 and rec["backend"] == "physics" and "by_deviation" in rec
    ppo = tmp_path / "ppo"
    assert main(["rl", "--algo", "ppo", "--env", "gridnav/PhysicsNav-v0", "--steps", "512", "--out", str(ppo)]) == 0
    capsys.readouterr()
    js = tmp_path / "phys.json"
    assert main(["evaluate", "--policy", str(ppo), "--backend", "physics", "--worlds", "4", "--json", str(js)]) == 0
    assert "rl-ppo (physics)" in capsys.readouterr().out
    record = json.loads(js.read_text())
    assert record["backend"] == "physics" and record["episodes"] == 4


def test_rays_reach_the_policy_and_its_evaluation(tmp_path, capsys):
    """`rl --rays 16` trains on 16-ray observations; `evaluate` drives the policy with 16 rays
    and refuses a --rays that contradicts it."""
    out = tmp_path / "ppo16"
    assert main(["rl", "--steps", "256", "--rays", "16", "--out", str(out)]) == 0
    meta = json.loads((out / "policy.json").read_text())
    assert meta["env_kwargs"]["rays"] == 16 and meta["obs_dim"] == 18
    capsys.readouterr()
    js = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", str(out), "--worlds", "5", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["episodes"] == 5
    assert main(["evaluate", "--policy", str(out), "--worlds", "5", "--rays", "8"]) == 2
    assert "trained on 16 rays" in _err(capsys)


def test_rl_reports_the_steps_it_trained_not_the_steps_asked(tmp_path, capsys):
    """PPO collects whole rollouts (n_steps x n_envs), so `--steps 1` trains one rollout: the
    summary and policy.json say how many steps were trained, beside the number asked."""
    from gridnav.rl.config import default_config

    out = tmp_path / "one"
    assert main(["rl", "--steps", "1", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    base = default_config("ppo")
    assert summary["steps_asked"] == 1 and summary["steps"] == base.n_steps * base.n_envs
    assert json.loads((out / "policy.json").read_text())["info"]["steps_done"] == summary["steps"]


def test_the_learning_curves_example_plots_every_seed(tmp_path):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "curves.png"
    r = subprocess.run([sys.executable, "examples/rl_curves.py", "--out", str(out)], cwd=root, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "2 curves" in r.stdout and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
