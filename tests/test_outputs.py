"""Output safety: a command never writes over, into or around its own inputs (with ``--force``
or not), never replaces the working folder, a parent of it or a symlink, and one output has one
writer at a time (a lock beside it, held from the output checks to the final rename)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gridnav import DatasetConfig, generate_dataset, save_dataset
from gridnav.app.cli import main
from gridnav.files import is_lock_name, lock_path, output_lock

ROOT = Path(__file__).resolve().parents[1]
GRIDNAV = ROOT / ".venv" / "bin" / "gridnav"
if not GRIDNAV.exists():  # installed elsewhere: the console script beside this interpreter
    GRIDNAV = Path(sys.executable).parent / "gridnav"

MAP = "type octile\nheight 6\nwidth 8\nmap\n........\n........\n..@@@...\n........\n........\n........\n"
PGM = b"P5\n8 6\n255\n" + bytes([254] * 48)


def _tree(root: Path) -> dict:
    """Every entry under ``root``: relative path -> bytes (files), 'link -> target' or 'dir'."""
    out = {}
    for p in sorted(root.rglob("*")):
        key = str(p.relative_to(root))
        out[key] = f"link -> {os.readlink(p)}" if p.is_symlink() else "dir" if p.is_dir() else p.read_bytes()
    return out


def _one_line(rc, err, *words) -> str:
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gridnav: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def run_main(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """A small dataset (40 runs) outside every test's folders."""
    path = tmp_path_factory.mktemp("inputs") / "d.parquet"
    save_dataset(generate_dataset(DatasetConfig(runs=40, seed=1)), path)
    return path


def _dataset_in(folder: Path, data: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "d.parquet").write_bytes(data.read_bytes())
    return folder / "d.parquet"


# ----------------------------------------------------------------------------- inputs are sacred

def _eda_data_in_out(tmp, data):
    return ["eda", "--data", _dataset_in(tmp / "F", data), "--out", tmp / "F", "--force"]


def _fidelity_map_in_out(tmp, data):
    (tmp / "F").mkdir()
    (tmp / "F" / "in.map").write_text(MAP)
    return ["fidelity", "--map", tmp / "F" / "in.map", "--closed-loop-worlds", 0, "--out", tmp / "F", "--force"]


def _reproduce_cache_in_out(tmp, data):
    _dataset_in(tmp / "R" / "data", data)
    (tmp / "R" / "notes.txt").write_text("mine")
    return ["reproduce", "table3", "--models", "nb", "--runs", 40, "--workers", 1, "--out", tmp / "R",
            "--data-dir", tmp / "R" / "data", "--force"]


def _dagger_ros_image_in_out(tmp, data):
    (tmp / "A").mkdir()
    (tmp / "F").mkdir()
    (tmp / "F" / "m.pgm").write_bytes(PGM)
    (tmp / "A" / "m.yaml").write_text("image: ../F/m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return ["dagger", "--map", tmp / "A" / "m.yaml", "--runs", 5, "--iterations", 0, "--eval-worlds", 2,
            "--out", tmp / "F", "--force"]


def _reproduce_out_is_cache(tmp, data):
    return ["reproduce", "table3", "--models", "nb", "--runs", 40, "--workers", 1, "--out", tmp / "data",
            "--data-dir", tmp / "data"]


INPUT_CASES = {
    "eda-force-over-its-data": (_eda_data_in_out, "F/d.parquet"),
    "fidelity-force-over-its-map": (_fidelity_map_in_out, "F/in.map"),
    "reproduce-force-over-its-cache": (_reproduce_cache_in_out, "R/data"),
    "dagger-force-over-the-ros-image": (_dagger_ros_image_in_out, "../F/m.pgm"),
    "reproduce-out-is-its-cache": (_reproduce_out_is_cache, "data"),
}


@pytest.mark.parametrize("case", INPUT_CASES, ids=list(INPUT_CASES))
def test_an_output_never_holds_is_or_lies_inside_an_input(tmp_path, capsys, data, case):
    """Refused in one line before any work, --force or not, every file as it was."""
    make, named = INPUT_CASES[case]
    argv = make(tmp_path, data)
    before = _tree(tmp_path)
    rc, out, err = run_main(capsys, *argv)
    _one_line(rc, err, "an input of this command", named)
    assert out == "" and _tree(tmp_path) == before


def test_inputs_outside_the_output_are_fine(tmp_path, capsys, data):
    """The same commands with the input beside, not inside, the output folder run."""
    rc, _, err = run_main(capsys, "eda", "--data", data, "--out", tmp_path / "F")
    assert rc == 0, err
    assert (tmp_path / "F" / "eda.md").is_file() and not any(is_lock_name(p.name) for p in tmp_path.iterdir())


# ----------------------------------------------------------------------------- the working folder, symlinks

@pytest.mark.parametrize("out", [".", "..", "ABSOLUTE-PARENT"])
def test_the_working_folder_and_its_parents_are_refused_up_front(tmp_path, capsys, monkeypatch, data, out):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    out = tmp_path / "a" if out == "ABSOLUTE-PARENT" else out
    before = _tree(tmp_path)
    rc, stdout, err = run_main(capsys, "eda", "--data", data, "--out", out, "--force")
    _one_line(rc, err, "working folder")
    assert stdout == "" and _tree(tmp_path) == before


@pytest.mark.parametrize("argv", [["dagger", "--runs", 5, "--iterations", 0, "--eval-worlds", 2],
                                  ["rl", "--steps", 64]], ids=["dagger", "rl"])
def test_run_and_model_folders_refuse_the_working_folder(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_main(capsys, *argv, "--out", ".")
    _one_line(rc, err, "working folder")
    assert list(tmp_path.iterdir()) == []


def test_a_symlinked_report_folder_is_filled_never_replaced(tmp_path, capsys, data):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "LINK").symlink_to(target)
    rc, _, err = run_main(capsys, "eda", "--data", data, "--out", tmp_path / "LINK")
    assert rc == 0, err  # a link to a folder is fine to fill
    assert (tmp_path / "LINK").is_symlink() and (target / "eda.md").is_file()
    (target / "notes.txt").write_text("mine")  # now --force would replace the folder whole
    before = _tree(tmp_path)
    rc, _, err = run_main(capsys, "eda", "--data", data, "--out", tmp_path / "LINK", "--force")
    _one_line(rc, err, "symlink", str(tmp_path / "LINK"))
    assert _tree(tmp_path) == before


def test_rl_never_replaces_a_symlink(tmp_path, capsys):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "LINK").symlink_to(target)
    before = _tree(tmp_path)
    rc, _, err = run_main(capsys, "rl", "--steps", 64, "--out", tmp_path / "LINK")
    _one_line(rc, err, "symlink")
    assert _tree(tmp_path) == before


# ----------------------------------------------------------------------------- one writer per output

def test_an_output_locked_by_another_writer_is_refused_at_once(tmp_path, capsys):
    out = tmp_path / "new" / "d.parquet"
    with output_lock([out], "--out") as files:
        assert files == [lock_path(out)] and lock_path(out).read_text().split()[0] == str(os.getpid())
        rc, stdout, err = run_main(capsys, "generate", "--runs", 5, "--out", out)
        _one_line(rc, err, "--out", str(out), f"pid {os.getpid()}")
        assert stdout == "" and sorted(p.name for p in out.parent.iterdir()) == [lock_path(out).name]
    assert list(out.parent.iterdir()) == []  # released: its lock file removed
    rc, _, err = run_main(capsys, "generate", "--runs", 5, "--out", out)
    assert rc == 0, err
    assert sorted(p.name for p in out.parent.iterdir()) == ["d.parquet"]  # no lock file left


def test_a_lock_file_nobody_holds_does_not_block(tmp_path, capsys):
    """A killed writer's lock file (its flock went with the process) is taken over and removed."""
    out = tmp_path / "d.parquet"
    lock_path(out).write_text("999999999 0\n")
    rc, _, err = run_main(capsys, "generate", "--runs", 5, "--out", out)
    assert rc == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.parquet"]


def test_a_failed_run_releases_its_locks(tmp_path, capsys):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    rc, _, err = run_main(capsys, "eda", "--data", bad, "--out", tmp_path / "a" / "report")
    assert rc == 2, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "bad.parquet"]  # the lock's folder, empty
    rc, _, err = run_main(capsys, "eda", "--data", bad, "--out", tmp_path / "a" / "report")
    assert rc == 2 and "being written" not in err, err


def _wait_for_work(proc, folder: Path, name: str) -> None:
    """Until ``proc`` has begun its work on output ``name`` in ``folder`` (its staging folder
    ``.{name}.{pid}.*`` is there), or fail if it ends first."""
    while not any(p.name.startswith(f".{name}.{proc.pid}.") for p in folder.iterdir()):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)


LONG_DAGGER = ["dagger", "--runs", 3000, "--iterations", 50, "--eval-worlds", 2000, "--seed", 1]
SHORT_DAGGER = ["dagger", "--runs", 5, "--iterations", 0, "--eval-worlds", 2, "--seed", 2]


def _start(argv, cwd):
    return subprocess.Popen([str(GRIDNAV), *map(str, argv)], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_two_runs_into_one_folder_the_second_refused_before_its_work(tmp_path):
    first = _start(LONG_DAGGER + ["--out", "C"], tmp_path)
    try:
        _wait_for_work(first, tmp_path, "C")
        second = subprocess.run([str(GRIDNAV), *map(str, SHORT_DAGGER + ["--out", "C"])], cwd=tmp_path,
                                capture_output=True, text=True, timeout=600)
        _one_line(second.returncode, second.stderr, "'C'", f"pid {first.pid}")
        assert (tmp_path / ".C.lock").read_text().split()[0] == str(first.pid)
        assert second.stdout == "" and not (tmp_path / "C").exists()
        others = [p.name for p in tmp_path.iterdir() if p.name != ".C.lock"]
        assert len(others) == 1 and others[0].startswith(f".C.{first.pid}.")  # the first's staging only
        assert first.poll() is None  # the first run goes on
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=600)
    assert first.returncode == 130
    assert list(tmp_path.iterdir()) == []  # interrupted: no output, no staging, no lock file
    third = subprocess.run([str(GRIDNAV), *map(str, SHORT_DAGGER + ["--out", "C"])], cwd=tmp_path,
                           capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["C"]


def test_a_killed_writer_does_not_block_the_next_run(tmp_path):
    first = _start(LONG_DAGGER + ["--out", "C"], tmp_path)
    try:
        _wait_for_work(first, tmp_path, "C")
    finally:
        first.kill()
        first.communicate(timeout=600)
    assert (tmp_path / ".C.lock").exists()  # SIGKILL: the lock file stays (the kernel dropped its flock)
    again = subprocess.run([str(GRIDNAV), *map(str, SHORT_DAGGER + ["--out", "C"])], cwd=tmp_path,
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["C"]
