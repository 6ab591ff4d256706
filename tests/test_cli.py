"""The `gridnav` command: generate / world / info / demo, bad input, interrupted generation."""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gridnav import DatasetConfig, GridWorld, WorldConfig, astar, generate_dataset, generate_world, load_dataset
from gridnav.app.cli import main
from gridnav.dataset import dataset_config, expert_path

ROOT = Path(__file__).resolve().parents[1]
GRIDNAV = ROOT / ".venv" / "bin" / "gridnav"
if not GRIDNAV.exists():  # installed elsewhere: the console script beside this interpreter
    GRIDNAV = Path(sys.executable).parent / "gridnav"


def _files(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def run_main(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ----------------------------------------------------------------------------- generate

def test_generate_explicit_flags(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "data.parquet"  # missing parents are created
    rc, stdout, stderr = run_main(
        capsys, "generate", "--runs", 30, "--size", 12, "--obstacle-prob", 0.2, "--walls", 2,
        "--wall-min-len", 2, "--wall-max-len", 5, "--min-distance", 5, "--diagonal", "no-corner-cut",
        "--seed", 9, "--workers", 1, "--out", out)
    assert rc == 0, stderr
    assert stderr == ""
    want_cfg = DatasetConfig(runs=30, seed=9, workers=1, world=WorldConfig(
        size=12, obstacle_prob=0.2, wall_count=2, wall_min_len=2, wall_max_len=5,
        min_start_goal_distance=5.0, diagonal="no-corner-cut"))
    df = load_dataset(out)
    want = generate_dataset(want_cfg)
    assert df.equals(want)
    assert dataset_config(df) == want_cfg
    # One summary line: runs, rows, rows/s, file.
    lines = stdout.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"30 runs, {len(want)} rows ")
    assert "rows/s" in lines[0] and lines[0].endswith(str(out))
    assert _files(tmp_path) == ["a/b/data.parquet"]


def test_generate_preset_with_override_and_csv(tmp_path, capsys):
    out = tmp_path / "p.csv"
    rc, stdout, stderr = run_main(capsys, "generate", "--preset", "paper-10k-3walls", "--runs", 25,
                                  "--format", "csv", "--out", out)
    assert rc == 0, stderr
    want = generate_dataset(DatasetConfig(runs=25, world=WorldConfig(wall_count=3), expert="paper"))
    assert load_dataset(out).equals(want)
    assert out.read_text().splitlines()[0].startswith("timestamp,run_id,position_x,position_y,sensor_0")


def test_generate_csv_format_from_suffix(tmp_path, capsys):
    rc, _, stderr = run_main(capsys, "generate", "--runs", 5, "--out", tmp_path / "x.csv")
    assert rc == 0, stderr
    assert (tmp_path / "x.csv").read_text().startswith("timestamp,")


# ----------------------------------------------------------------------------- bad input

OUT = "sub/out.parquet"

BAD_GENERATE = [
    (["--runs", 5, "--obstacle-prob", 1.5], "obstacle_prob"),
    (["--runs", 5, "--obstacle-prob", -0.1], "obstacle_prob"),
    (["--runs", 5, "--obstacle-prob", "nan"], "obstacle_prob"),
    (["--runs", 5, "--obstacle-prob", "lots"], "--obstacle-prob"),
    (["--runs", 5, "--size", 1], "size"),
    (["--runs", 5, "--size", 0], "size"),
    (["--runs", 5, "--size", "big"], "--size"),
    (["--runs", 0], "--runs"),
    (["--runs", -4], "--runs"),
    (["--runs", "ten"], "--runs"),
    (["--runs", "2.5"], "--runs"),
    (["--runs", 5, "--walls", 2, "--wall-min-len", 6, "--wall-max-len", 4], "wall_max_len"),
    (["--runs", 5, "--walls", 2, "--wall-max-len", 21], "wall_max_len"),
    (["--runs", 5, "--walls", 1, "--size", 10, "--min-distance", 3, "--wall-max-len", 11], "wall_max_len"),
    (["--runs", 5, "--walls", -1], "wall_count"),
    (["--runs", 5, "--min-distance", 27], "min_start_goal_distance"),  # 19*sqrt(2) = 26.87 is the max
    (["--runs", 5, "--size", 5, "--min-distance", 5.7], "min_start_goal_distance"),
    (["--runs", 5, "--min-distance", -1], "min_start_goal_distance"),
    (["--preset", "paper-1k"], "preset"),
    (["--preset", "paper-3k", "--diagonal", "diagonal"], "diagonal"),
    (["--runs", 5, "--diagonal", "no_corner_cut"], "diagonal"),
    (["--runs", 5, "--format", "xlsx"], "format"),
    (["--runs", 5, "--seed", -1], "seed"),
    (["--runs", 5, "--seed", "abc"], "--seed"),
    (["--runs", 5, "--workers", 0], "workers"),
]


@pytest.mark.parametrize("args, names", BAD_GENERATE, ids=[" ".join(map(str, a)) for a, _ in BAD_GENERATE])
def test_generate_bad_input(tmp_path, capsys, monkeypatch, args, names):
    monkeypatch.chdir(tmp_path)
    rc, stdout, stderr = run_main(capsys, "generate", *args, "--out", OUT)
    assert rc == 2
    assert stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("gridnav: error:") and names in lines[0]
    assert "Traceback" not in stderr
    assert _files(tmp_path) == []


def test_generate_out_is_existing_folder(tmp_path, capsys):
    (tmp_path / "folder").mkdir()
    rc, stdout, stderr = run_main(capsys, "generate", "--runs", 5, "--out", tmp_path / "folder")
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and "out" in stderr and "folder" in stderr
    assert _files(tmp_path) == []


def test_generate_missing_out(capsys):
    rc, _, stderr = run_main(capsys, "generate", "--runs", 5)
    assert rc == 2 and len(stderr.splitlines()) == 1 and "--out" in stderr


def test_generate_impossible_world_is_one_line_and_no_file(tmp_path, capsys):
    rc, stdout, stderr = run_main(capsys, "generate", "--runs", 3, "--obstacle-prob", 1.0, "--out",
                                  tmp_path / "d" / "x.parquet")
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and "no free start and goal" in stderr
    assert _files(tmp_path) == []


def test_generate_out_parent_is_a_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    rc, _, stderr = run_main(capsys, "generate", "--runs", 5, "--out", tmp_path / "afile" / "x.parquet")
    assert rc == 2 and len(stderr.splitlines()) == 1


def test_info_missing_file(tmp_path, capsys):
    rc, stdout, stderr = run_main(capsys, "info", tmp_path / "nope.parquet")
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and "no such file" in stderr and "nope.parquet" in stderr
    assert _files(tmp_path) == []


@pytest.mark.parametrize("name, content", [
    ("notes.parquet", "just text\n"), ("notes.txt", "just text\n"), ("table.csv", "a,b\n1,2\n"),
])
def test_info_not_a_dataset(tmp_path, capsys, name, content):
    (tmp_path / name).write_text(content)
    rc, stdout, stderr = run_main(capsys, "info", tmp_path / name)
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and "not" in stderr and name in stderr
    assert _files(tmp_path) == [name]


def test_info_on_a_foreign_parquet(tmp_path, capsys):
    import pandas as pd

    pd.DataFrame({"x": [1.0]}).to_parquet(tmp_path / "f.parquet")
    rc, _, stderr = run_main(capsys, "info", tmp_path / "f.parquet")
    assert rc == 2 and len(stderr.splitlines()) == 1 and "missing columns" in stderr


def test_unknown_command_and_no_command(capsys):
    rc, _, stderr = run_main(capsys, "frobnicate")
    assert rc == 2 and len(stderr.splitlines()) == 1 and "frobnicate" in stderr
    rc, _, stderr = run_main(capsys)
    assert rc == 2 and len(stderr.splitlines()) == 1


def test_world_negative_seed(capsys):
    rc, _, stderr = run_main(capsys, "world", "--seed", -1)
    assert rc == 2 and len(stderr.splitlines()) == 1 and "seed" in stderr


@pytest.mark.parametrize("size", [2, 3, 4, 5, 7])
def test_world_small_sizes(capsys, size):
    rc, stdout, stderr = run_main(capsys, "world", "--seed", 0, "--size", size)
    assert rc == 0, stderr
    assert GridWorld.from_ascii("\n".join(stdout.splitlines()[:size])).occupancy.shape == (size, size)


@pytest.mark.parametrize("args, name", [
    (["--size", 1], "size"), (["--obstacle-prob", 2], "obstacle_prob"), (["--diagonal", "x"], "diagonal"),
    (["--walls", -2], "wall_count"), (["--seed", "s"], "--seed"),
])
def test_world_bad_input(capsys, args, name):
    rc, stdout, stderr = run_main(capsys, "world", *args)
    assert rc == 2 and stdout == ""
    assert len(stderr.splitlines()) == 1 and name in stderr


def test_bad_input_through_the_real_console_script(tmp_path):
    """A real process: exit 2, one line on stderr, no traceback, no file."""
    (tmp_path / "junk.parquet").write_bytes(b"\x00\x01 not parquet")
    cases = [
        (["generate", "--runs", "5", "--obstacle-prob", "2", "--out", "o.parquet"], "obstacle_prob"),
        (["info", "junk.parquet"], "junk.parquet"),
    ]
    for argv, needle in cases:
        p = subprocess.run([str(GRIDNAV), *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, (argv, p.stderr)
        assert p.stdout == ""
        assert len(p.stderr.splitlines()) == 1 and needle in p.stderr, (argv, p.stderr)
        assert "Traceback" not in p.stderr
    assert _files(tmp_path) == ["junk.parquet"]


# ----------------------------------------------------------------------------- world, info, demo

@pytest.mark.parametrize("expert", [None, "paper", "astar-goal"])
def test_world_prints_the_generated_world_and_its_path(capsys, expert):
    rc, stdout, _ = run_main(capsys, "world", "--seed", 5, "--walls", 2, *(["--expert", expert] if expert else []))
    assert rc == 0
    lines = stdout.splitlines()
    assert len(lines) == 21
    w = generate_world(WorldConfig(wall_count=2), np.random.default_rng(5))
    printed = GridWorld.from_ascii("\n".join(lines[:20]))
    assert printed == w
    path = expert_path(w, expert or "bearing")
    assert f"expert {expert or 'bearing'}" in lines[20]
    stars = {(x, 19 - r) for r, line in enumerate(lines[:20]) for x, c in enumerate(line) if c == "*"}
    assert stars == set(path[1:-1])
    cost = sum(math.sqrt(2.0) if a[0] != b[0] and a[1] != b[1] else 1.0 for a, b in zip(path, path[1:]))
    assert f"start {w.start}" in lines[20] and f"goal {w.goal}" in lines[20]
    assert f"moves {len(path) - 1}" in lines[20] and f"cost {cost:.3f}" in lines[20]


def test_world_small_grid_and_no_corner_cut(capsys):
    rc, stdout, _ = run_main(capsys, "world", "--seed", 2, "--size", 6, "--diagonal", "no-corner-cut")
    assert rc == 0
    w = GridWorld.from_ascii("\n".join(stdout.splitlines()[:6]))
    astar(w.occupancy, w.start, w.goal, "no-corner-cut")  # connected under the asked rule


def test_info_summary(tmp_path, capsys):
    config = DatasetConfig(runs=40, seed=3)
    from gridnav import save_dataset

    df = generate_dataset(config)
    save_dataset(df, tmp_path / "d.parquet")
    save_dataset(df, tmp_path / "d.csv")
    rc, stdout, _ = run_main(capsys, "info", tmp_path / "d.parquet")
    assert rc == 0
    lines = stdout.splitlines()
    assert lines[0] == f"rows {len(df)}  runs 40  rows/run {len(df) / 40:.2f}"
    assert json.dumps(config.to_dict()) in lines[1]
    counts = np.bincount(df["action"].to_numpy(), minlength=8)
    for name, n in zip(("N", "NE", "E", "SE", "S", "SW", "W", "NW"), counts):
        assert f" {name} {n} (" in " " + lines[2].removeprefix("actions")
    rc, stdout, _ = run_main(capsys, "info", tmp_path / "d.csv")
    assert rc == 0 and stdout.splitlines()[0] == lines[0] and "not recorded" in stdout


def test_demo(tmp_path, capsys):
    out = tmp_path / "demo"
    rc, stdout, stderr = run_main(capsys, "demo", "--runs", 60, "--seed", 1, "--worlds", 10, "--episodes", 1,
                                  "--models", "rf", "--out", out)
    assert rc == 0, stderr
    df = load_dataset(out / "paper-3k-free.parquet")
    assert df.equals(generate_dataset(DatasetConfig(runs=60, seed=1, expert="paper")))
    ncc = load_dataset(out / "paper-3k-no-corner-cut.parquet")
    assert ncc.attrs["gridnav"]["config"]["world"]["diagonal"] == "no-corner-cut"
    for f in ("models/rf-free/manifest.json", "models/rf-no-corner-cut/manifest.json", "fidelity/report.md",
              "fidelity/summary.json", "demo.rrd", "demo.mp4", "results.md"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    results = (out / "results.md").read_text()
    for row in ("| expert (grid) | 10 | 1.000", "| rf (grid) | 10 |", "| expert (physics) | 10 | 1.000", "| rf (physics) | 10 |"):
        assert row in results and row in stdout
    assert f"rows {len(df)}" in stdout and "*" in stdout and "rerun " in stdout


def test_demo_out_is_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    rc, _, stderr = run_main(capsys, "demo", "--runs", 5, "--out", tmp_path / "f")
    assert rc == 2 and len(stderr.splitlines()) == 1 and "--out" in stderr
    assert _files(tmp_path) == ["f"]


# ----------------------------------------------------------------------------- interruption

def _children(pid: int) -> list[int]:
    """Child process ids of ``pid`` (Linux /proc; empty where unavailable)."""
    out = []
    for f in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(c) for c in f.read_text().split()]
        except OSError:
            pass
    return out


def _children_visible() -> bool:
    """Whether this kernel lists child processes in /proc/<pid>/task/<tid>/children
    (CONFIG_PROC_CHILDREN); without it, worker processes cannot be waited for."""
    return Path(f"/proc/{os.getpid()}/task/{threading.get_native_id()}/children").exists()


needs_children = pytest.mark.skipif(not _children_visible(),
                                    reason="the kernel has no /proc/<pid>/task/*/children to see worker processes")


def _wait_for(p, condition, what: str, timeout: float = 60.0) -> None:
    """Poll ``condition()`` until it holds; fail (killing ``p``) if ``p`` exits or ``timeout``
    seconds pass first."""
    deadline = time.monotonic() + timeout
    while not condition():
        if p.poll() is not None or time.monotonic() > deadline:
            p.kill()
            out, err = p.communicate()
            pytest.fail(f"{what}: rc={p.returncode} {err}")
        time.sleep(0.02)


def _start_big_generate(folder: Path, *extra, new_session=False, workers=0):
    """A real `gridnav generate` of 2,000,000 runs into ``folder``; returns once its temporary
    ``.part`` file exists (the process is inside the atomic write, generating) and, with
    ``workers``, once that many worker processes run."""
    def child_setup():  # Ctrl-C must reach Python even if our own parent ignores SIGINT
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen([str(GRIDNAV), "generate", "--runs", "2000000", *extra, "--out", str(folder / "big.parquet")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=child_setup, start_new_session=new_session)
    _wait_for(p, lambda: folder.is_dir() and any(n.name.endswith(".part") for n in folder.iterdir()),
              "generation did not start")
    if workers:
        _wait_for(p, lambda: len(_children(p.pid)) >= workers, "workers did not start")
    return p


def _finish(p):
    try:
        out, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("gridnav generate did not exit within 60 s of the signal")
    return out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_generation_leaves_no_file(tmp_path, sig):
    folder = tmp_path / "data"
    p = _start_big_generate(folder)
    p.send_signal(sig)
    out, err = _finish(p)
    assert p.returncode != 0
    assert err.splitlines() == ["gridnav: interrupted"]
    assert "Traceback" not in err
    assert not (folder / "big.parquet").exists()
    assert list(folder.iterdir()) == []  # no leftover .part temp file


@pytest.mark.slow
@needs_children
def test_ctrl_c_with_two_workers_leaves_no_file(tmp_path):
    # Ctrl-C on a terminal signals the whole process group: the workers too.
    folder = tmp_path / "data"
    p = _start_big_generate(folder, "--workers", "2", new_session=True, workers=2)
    os.killpg(p.pid, signal.SIGINT)
    out, err = _finish(p)
    assert p.returncode != 0
    assert err.splitlines()[-1] == "gridnav: interrupted"
    assert list(folder.iterdir()) == []


@needs_children
def test_interrupt_with_two_workers_prints_no_traceback(tmp_path):
    # `kill` of the parent: it terminates its pool; the workers must not print tracebacks.
    folder = tmp_path / "data"
    p = _start_big_generate(folder, "--workers", "2", workers=2)
    p.send_signal(signal.SIGTERM)
    out, err = _finish(p)
    assert "Traceback" not in err
    assert err.splitlines() == ["gridnav: interrupted"]
    assert list(folder.iterdir()) == []
