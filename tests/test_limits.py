"""Resource limits: a full disk, a read-only folder, too little memory or a request above a
stated bound is one line on stderr and exit status 2, with nothing left at the output path; a
killed run's partial file is removed (and reported) by the next run on the same path."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gridnav import ConfigError, WorldConfig
from gridnav.files import AtomicFile, stale_temporaries, temp_name
from gridnav.world import max_walls

ROOT = Path(__file__).resolve().parents[1]


def _gridnav(*argv, fsize=None, address_space=None):
    """Run ``gridnav argv`` with an optional file-size limit (a full disk, as the writer sees it:
    EFBIG, with SIGXFSZ ignored) or address-space limit (too little memory)."""
    def setup():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        if address_space is not None:
            resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    p = subprocess.run([sys.executable, "-m", "gridnav.app.cli", *map(str, argv)], cwd=ROOT, capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, preexec_fn=setup, timeout=300)
    return p.returncode, p.stderr


def _one_line(err: str, *words) -> None:
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gridnav: error: "), err
    for w in words:
        assert w in lines[0], err


@pytest.mark.parametrize("argv, limit", [
    (["generate", "--runs", 20000], 200_000),
    (["generate", "--runs", 20000, "--format", "csv"], 200_000),
    (["evaluate", "--policy", "random", "--worlds", 30, "--json"], 100),
    (["record", "--episodes", 4], 100_000),
    (["video", "--episodes", 1], 20_000),
], ids=["parquet", "csv", "evaluate-json", "record", "video"])
def test_full_disk_is_one_line_and_leaves_nothing(tmp_path, argv, limit):
    ext = {"generate": ".csv" if "csv" in argv else ".parquet", "evaluate": ".json", "record": ".rrd", "video": ".mp4"}
    out = tmp_path / "out" / f"result{ext[argv[0]]}"
    args = [*argv, out] if argv[-1] == "--json" else [*argv, "--out", out]
    rc, err = _gridnav(*args, fsize=limit)
    assert rc == 2
    if argv[0] == "record":  # Rerun's writer thread logs the failure itself first; ours is the last line
        err = err.strip().splitlines()[-1]
        _one_line(err, "could not be written", str(out))
    else:
        _one_line(err, "File too large", str(out))
    assert list(out.parent.iterdir()) == []


@pytest.mark.parametrize("argv", [["generate", "--runs", 50], ["record", "--episodes", 1]], ids=["generate", "record"])
def test_a_folder_that_cannot_be_written_is_one_line(argv):
    # /sys refuses new files even to root (chmod would not stop root)
    target = Path("/sys") / ("gridnav-test.parquet" if argv[0] == "generate" else "gridnav-test.rrd")
    if not Path("/sys").is_dir() or os.access("/sys", os.W_OK) and os.geteuid() != 0:
        pytest.skip("needs a /sys that refuses new files")
    rc, err = _gridnav(*argv, "--out", target)
    assert rc == 2
    _one_line(err, str(target))
    assert not target.exists() and not any(Path("/sys").glob(".gridnav-test*"))


def test_too_little_memory_is_one_line(tmp_path):
    out = tmp_path / "big.parquet"
    rc, err = _gridnav("generate", "--runs", 4, "--size", 1000, "--out", out, address_space=2**30)
    if rc == 0:
        pytest.skip("1 GiB of address space was enough on this machine")
    assert rc == 2
    _one_line(err, "out of memory")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_walls_are_bounded_by_the_grid():
    assert max_walls(20, 10) == 160
    WorldConfig(wall_count=160)
    with pytest.raises(ConfigError, match=r"wall_count: 161 .*\[0, 160\]"):
        WorldConfig(wall_count=161)
    with pytest.raises(ConfigError, match="wall_count"):
        WorldConfig(size=1000, wall_count=10**8, wall_max_len=10)


def test_huge_walls_on_the_command_line_is_one_line(tmp_path):
    from gridnav.app.cli import main

    rc = main(["generate", "--runs", "10", "--walls", str(10**8), "--out", str(tmp_path / "w.parquet")])
    assert rc == 2 and list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- partial files

def test_temporary_names_carry_the_writer_pid(tmp_path):
    t = temp_name(tmp_path / "d.parquet", ".rrd")
    assert t.parent == tmp_path and t.name.startswith(f".d.parquet.{os.getpid()}.") and t.name.endswith(".part.rrd")


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_dead_writers_temporary_is_removed_once_and_reported(tmp_path, caplog):
    target = tmp_path / "d.json"
    dead = tmp_path / f".d.json.{_dead_pid()}.0123abcd.part"
    alive = tmp_path / f".d.json.{os.getpid()}.89abcdef.part"  # a live writer (this process)
    other = tmp_path / f".e.json.{_dead_pid()}.0123abcd.part"  # another target's
    for f in (dead, alive, other):
        f.write_text("half")
    assert stale_temporaries(target) == [dead]
    with caplog.at_level("WARNING", logger="gridnav"):
        with AtomicFile(target) as tmp:
            tmp.write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([alive.name, other.name, "d.json"])
    assert [r.getMessage() for r in caplog.records] == [f"removed {dead}, a partial file left by a killed run"]
    caplog.clear()
    with caplog.at_level("WARNING", logger="gridnav"), AtomicFile(target) as tmp:
        tmp.write_text("{}")
    assert caplog.records == []  # reported once


def test_staging_folders_of_killed_runs_are_removed_by_the_next_write(tmp_path, caplog):
    """A killed multi-file write (a model folder, a report's file set) leaves a hidden staging
    folder named like a temporary; the next write to the same place removes it and says so."""
    from gridnav.files import atomic_folder, file_set

    model, report = tmp_path / "m", tmp_path / "r"
    report.mkdir()
    dead_model = tmp_path / f".m.{_dead_pid()}.0123abcd.part"
    dead_files = report / f".files.{_dead_pid()}.89abcdef.part"
    for d in (dead_model, dead_files):
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "half.bin").write_bytes(b"x" * 100)
    with caplog.at_level("WARNING", logger="gridnav"):
        with atomic_folder(model) as tmp:
            (tmp / "manifest.json").write_text("{}")
        with file_set(report) as tmp:
            (tmp / "report.md").write_text("# r")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "r"]
    assert sorted(p.name for p in report.iterdir()) == ["report.md"]
    assert sorted(r.getMessage() for r in caplog.records) == sorted(
        f"removed {d}, a partial file left by a killed run" for d in (dead_model, dead_files))


@pytest.mark.parametrize("length", [200, 247, 255])
def test_a_temporary_fits_whenever_its_final_name_does(tmp_path, length):
    """A legal name of up to 255 bytes can be written: its temporary's name is shortened (a
    hash of the name) where the tail would pass the limit, and is still found as stale."""
    from gridnav.files import atomic_folder

    name = "é" * ((length - 5) // 2) + "x" * ((length - 5) % 2) + ".json"
    assert len(os.fsencode(name)) == length
    target = tmp_path / name
    with AtomicFile(target) as tmp:
        assert len(os.fsencode(tmp.name)) <= 255
        tmp.write_text("{}")
    assert target.read_text() == "{}" and [p.name for p in tmp_path.iterdir()] == [name]
    dead = temp_name(target).with_name(temp_name(target).name.replace(f".{os.getpid()}.", f".{_dead_pid()}.", 1))
    dead.write_text("half")
    assert stale_temporaries(target) == [dead]
    folder = tmp_path / name.replace(".json", "")
    with atomic_folder(folder) as tmp:
        (tmp / "a").write_text("1")
    assert (folder / "a").read_text() == "1"


def test_a_killed_generate_is_cleaned_by_the_next_run(tmp_path):
    out = tmp_path / "d.parquet"
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", "generate", "--runs", "2000000", "--workers", "2",
                          "--out", str(out)], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not [f for f in tmp_path.iterdir() if f.name.endswith(".part")]:
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.5)
    os.killpg(p.pid, signal.SIGKILL)  # as a power loss would: no cleanup at all
    p.wait()
    (partial,) = [f for f in tmp_path.iterdir() if f.name != ".d.parquet.lock"]  # its lock file stays too, unheld
    assert partial.name.startswith(f".d.parquet.{p.pid}.")
    rc, err = _gridnav("generate", "--runs", 20, "--out", out)
    assert rc == 0
    assert err.splitlines() == [f"gridnav: warning: removed {partial}, a partial file left by a killed run"]
    assert [f.name for f in tmp_path.iterdir()] == ["d.parquet"]


def _rrd_rows(path):
    """Every logged row of a .rrd as (entity, static, {column: value}), sorted, without the row
    ids and the recording's start time: its content whatever its chunking."""
    import warnings

    from rerun.chunk import RrdReader

    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no footer: Rerun warns that it scans the whole file
        reader = RrdReader(path)
    for c in reader.stream():
        b = c.to_record_batch()
        names = [n for n in b.schema.names
                 if "RowId" not in n and "row_id" not in n and n != "RecordingInfo:start_time"]
        cols = {n: b.column(n).to_pylist() for n in names}
        for r in range(b.num_rows):
            values = sorted((n, cols[n][r]) for n in names if cols[n][r] is not None)
            rows.append(repr((c.entity_path, c.is_static, values)))
    return sorted(rows)


def test_a_large_recording_streams_without_the_footer_and_holds_the_same_data(tmp_path):
    """Rerun's file sink keeps a footer's manifest in memory for the whole file (issue 11: RSS
    passed 1 GiB at 10^4 episodes): past ``footer_episodes`` the file is streamed without one,
    with the same rows, and still loads (rerun rrd verify without the footer check)."""
    from viz.record import RecordConfig, record_episodes
    from viz.scene import build_tracks

    from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes

    cfg = EvalConfig()
    tracks = build_tracks(run_episodes(ExpertPolicy(), eval_worlds(WorldConfig(wall_count=1), 3, seed=5), cfg), cfg)
    footed, streamed = tmp_path / "a.rrd", tmp_path / "b.rrd"
    record_episodes(tracks, footed)
    record_episodes(tracks, streamed, RecordConfig(footer_episodes=2))
    rerun = Path(sys.executable).with_name("rerun")
    assert subprocess.run([str(rerun), "rrd", "verify", str(footed)], capture_output=True).returncode == 0
    assert subprocess.run([str(rerun), "rrd", "verify", str(streamed)], capture_output=True).returncode != 0  # no footer
    res = subprocess.run([str(rerun), "rrd", "verify", "--check-footers", "false", str(streamed)], capture_output=True)
    assert res.returncode == 0, res.stderr
    a, b = _rrd_rows(footed), _rrd_rows(streamed)
    assert len(a) > 100 and a == b
    assert streamed.stat().st_size < footed.stat().st_size
