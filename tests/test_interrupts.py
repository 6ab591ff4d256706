"""Interrupts at random moments: every interrupted command exits 130 within a second of the
signal and leaves nothing at its output path but, at most, the complete file (when the signal
came after the command committed it); never a temporary.

Each trial is a real ``gridnav`` process in its own session (so that, as with Ctrl-C on a
terminal, the signal reaches the whole process group: workers too), signalled a seeded random
delay after its ``main`` started (known from /proc: main installs the SIGTERM handler).

A signal can only change what a process does while it runs: one that lands once the kernel is
already tearing the process down (its exit status fixed, /proc shows it exiting) cannot make it
exit 130. Such a trial must have exited 0 with the complete file; any other status, or a 0 from
a process that was not already exiting when signalled, fails."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LATENCY = 1.0
"""Seconds within which an interrupted command must have exited."""

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")


def _catches_sigterm(pid: int) -> bool:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


PF_EXITING = 0x4
"""The kernel's "getting shut down" task flag (/proc/PID/stat field 9), set when exit starts."""


def _exiting(pid: int) -> bool:
    """Whether process ``pid`` (not yet reaped) is already exiting: a zombie, or PF_EXITING set."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return True
    return fields[0] in ("Z", "X", "x") or bool(int(fields[6]) & PF_EXITING)


@pytest.fixture(autouse=True)
def _sigint_reaches_the_children():
    """Ctrl-C must reach the children even if this process inherited SIGINT ignored: with a
    handler here, exec gives each child the default action (an ignored signal would stay
    ignored). Set here, not in a ``preexec_fn``, which may deadlock a child forked while
    another thread holds a lock (``_run_all`` starts children from two threads)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _seconds_from_main_to_exit(argv) -> float:
    """How long an unsignalled run of ``gridnav argv`` takes from its ``main`` to its exit."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", *map(str, argv)], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while not _catches_sigterm(p.pid) and p.poll() is None:
        time.sleep(0.005)
    t0 = time.monotonic()
    assert p.wait(120) == 0
    return time.monotonic() - t0


def _trial(argv, delay: float) -> dict:
    """Run ``gridnav argv``; ``delay`` s after its main starts, SIGINT its process group."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", *map(str, argv)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    deadline = time.monotonic() + 120
    while not _catches_sigterm(p.pid) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(delay)
    sent = p.poll() is None
    t0 = time.monotonic()
    exiting = False
    if sent:
        os.killpg(p.pid, signal.SIGINT)
        exiting = _exiting(p.pid)  # read at once: only a process already exiting may ignore it
    try:
        out, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
    latency = time.monotonic() - t0
    group_left = _group_alive(p.pid, t0 + LATENCY)
    if group_left:
        os.killpg(p.pid, signal.SIGKILL)
    return {"sent": sent, "latency": latency, "rc": p.returncode, "err": err, "argv": argv, "group_left": group_left,
            "exiting": exiting}


def _group_alive(pgid: int, until: float) -> list[str]:
    """The processes of group ``pgid`` (workers) that still run at time ``until``, as
    "pid (name) state" lines. Zombies do not count: a spawning parent leaves its resource tracker
    to exit after it, and this container's init may never reap it."""
    while True:
        left = []
        for entry in Path("/proc").iterdir():
            try:
                stat = (entry / "stat").read_text()
            except (OSError, ValueError):
                continue
            head, tail = stat.rsplit(")", 1)
            state, _ppid, group = tail.split()[:3]
            if int(group) == pgid and state != "Z":
                left.append(f"{head}) {state}")
        if not left or time.monotonic() > until:
            return left
        time.sleep(0.01)


def _run_all(cases, parallel: int = 2) -> list[dict]:
    results: list = [None] * len(cases)
    lock = threading.Lock()
    todo = list(enumerate(cases))

    def worker():
        while True:
            with lock:
                if not todo:
                    return
                i, (argv, delay) = todo.pop(0)
            results[i] = _trial(argv, delay)

    threads = [threading.Thread(target=worker) for _ in range(parallel)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results


def _leftovers(folder: Path, allowed: set[str]) -> list[str]:
    return sorted(n.name for n in folder.iterdir() if n.name not in allowed)


_LATE_SIGNAL = """
import os, signal, sys
from gridnav.app import cli

def late_signal(sent=[], write=os.write, kill=os.kill, getpid=os.getpid, pid=os.getpid(), sig=signal.SIGINT):
    # SIGINT to ourselves, once, at the process's last moment (not in a forked worker); all it
    # uses is bound here, since the teardown may already have cleared this module's globals
    if not sent and getpid() == pid:
        sent.append(1)
        write(2, b"late signal\\n")
        kill(pid, sig)

class AtTeardown:  # freed with __main__'s globals, in Python's interpreter teardown (if any)
    def __del__(self, late_signal=late_signal):
        late_signal()

real_exit = os._exit
def last_exit(code):  # the program's own last step (if it ends with os._exit)
    late_signal()
    real_exit(code)

os._exit = last_exit
keep = AtTeardown()
sys.argv = ["gridnav", *sys.argv[1:]]
cli.main()
"""


@pytest.mark.parametrize("argv", [["generate", "--runs", 2000, "--workers", 2], ["world", "--seed", 3]])
def test_a_signal_in_the_programs_last_moment_exits_130_with_the_complete_file(tmp_path, argv):
    # CPython puts SIGINT back to its default action before it destroys modules (_PySignal_Fini in
    # Py_FinalizeEx): a signal after `main` returned then killed the process (-2) instead of 130.
    import pyarrow.parquet as pq

    out = tmp_path / "d.parquet"
    argv = [*argv, "--out", out] if argv[0] == "generate" else argv
    p = subprocess.run([sys.executable, "-c", _LATE_SIGNAL, *map(str, argv)], cwd=ROOT, capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert "late signal" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 130, (p.returncode, p.stderr)
    if argv[0] == "generate":  # the output was committed before the signal: it stays, whole
        assert sorted(n.name for n in tmp_path.iterdir()) == ["d.parquet"]
        assert pq.read_metadata(out).num_rows > 2000 * 10
        assert p.stdout.startswith("2000 runs, ")


def test_sigint_at_random_moments_always_exits_130_leaving_nothing(tmp_path):
    import pyarrow.parquet as pq

    rng = random.Random(11)
    # A short run is signalled anywhere in its life, its end (commit and exit) included: from its
    # main's start to a little past its duration here and now (which depends on the machine's load)
    short = 1.1 * _seconds_from_main_to_exit(["generate", "--runs", 6000, "--workers", 2, "--out", tmp_path / "t.parquet"])
    cases, outs = [], []
    for i in range(54):  # generate, 2 workers: long runs (always cut) and short ones (cut anywhere)
        out = tmp_path / f"g{i}" / "d.parquet"
        runs = 200000 if i % 2 else 6000
        cases.append((["generate", "--runs", runs, "--workers", 2, "--out", out], rng.uniform(0.0, 1.2 if i % 2 else short)))
        outs.append((out, runs))
    for i in range(4):
        out = tmp_path / f"e{i}" / "m.json"
        cases.append((["evaluate", "--policy", "random", "--worlds", 3000, "--json", out], rng.uniform(0.0, 1.0)))
        outs.append((out, None))
    for i in range(4):
        out = tmp_path / f"r{i}" / "x.rrd"
        cases.append((["record", "--episodes", 60 if i % 2 else 2, "--out", out], rng.uniform(0.0, 1.5)))
        outs.append((out, None))
    results = _run_all(cases)
    cut = 0
    for r, (out, runs) in zip(results, outs):
        where = f"{' '.join(map(str, r['argv']))}: rc={r['rc']} {r['err'][-300:]}"
        assert "Traceback" not in r["err"], where
        folder = out.parent
        if not r["sent"] or (r["exiting"] and r["rc"] == 0):  # finished before the signal, or its
            assert r["rc"] == 0, where  # exit was under way when the signal came (see the docstring)
            assert _leftovers(folder, {out.name}) == [] and out.exists(), where
            if runs is not None:
                assert pq.read_metadata(out).num_rows > runs * 10, where
            continue
        assert r["rc"] == 130, where
        assert r["latency"] < LATENCY, f"{where}: exited {r['latency']:.2f} s after the signal"
        assert not r["group_left"], f"{where}: a worker outlived the signal by {LATENCY} s"
        assert not folder.exists() or _leftovers(folder, {out.name}) == [], where  # no temporaries
        if out.exists():  # the signal came after the commit: the file is whole
            if runs is not None:
                assert pq.read_metadata(out).num_rows > runs * 10, where
        else:
            cut += 1
            assert r["err"].splitlines()[-1] == "gridnav: interrupted", where
    assert cut >= 50, f"only {cut} of {len(cases)} runs were interrupted before their output was written (short: {short:.2f} s)"


def test_sigint_while_reproduce_trains_in_spawned_workers_exits_130_in_one_line(tmp_path):
    """The reproduction's training pool (spawned workers) stops at once on Ctrl-C: exit 130, the
    one line, no worker left, no report. (On multiprocessing.Pool it also printed the resource
    tracker's 'leaked semaphore' warning, since the program ends with os._exit.)"""
    out, data = tmp_path / "rep", tmp_path / "data"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = ["reproduce", "table3", "--runs", "300", "--workers", "2", "--models", "svm,mlp",
            "--out", str(out), "--data-dir", str(data)]
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", *argv], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    lines = []
    for line in p.stderr:  # the first finished job: both workers are up and training
        lines.append(line.rstrip("\n"))
        if line.startswith("[ 1/"):
            break
    assert p.poll() is None, "\n".join(lines)
    os.killpg(p.pid, signal.SIGINT)
    t0 = time.monotonic()
    try:
        rest = p.communicate(timeout=30)[1]
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        rest = p.communicate()[1]
    latency = time.monotonic() - t0
    group_left = _group_alive(p.pid, t0 + LATENCY)
    if group_left:
        os.killpg(p.pid, signal.SIGKILL)
    where = "\n".join(lines + [rest] + group_left)
    assert p.returncode == 130 and latency < LATENCY and not group_left, where
    assert rest.splitlines()[-1] == "gridnav: interrupted", where
    assert not any(w in rest for w in ("Traceback", "Warning", "leaked")), where
    assert not out.exists() or list(out.iterdir()) == [], where


def test_an_interrupt_swallowed_in_a_finaliser_is_honoured_without_a_report(monkeypatch):
    """A signal that lands in a __del__ (or a weakref callback of the garbage collector) raises
    there, where Python can only print "Exception ignored in ..." (seen under `gridnav eda`):
    the report is dropped, the interrupt is still honoured by check(), and any other unraisable
    exception still reaches the hook that was there before."""
    from gridnav import interrupts

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda report: seen.append(report.exc_type))

    class SignalsInDel:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, inside the finaliser

    class FailsInDel:
        def __del__(self):
            raise ValueError("a real error")

    previous = interrupts.install()
    try:
        SignalsInDel()
        assert interrupts.requested() == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
        FailsInDel()
    finally:
        interrupts.restore(previous)
    assert seen == [ValueError]
    SignalsInDel.__del__ = lambda self: (_ for _ in ()).throw(KeyboardInterrupt())
    SignalsInDel()  # restored: the hook from before sees an interrupt's report again
    assert seen == [ValueError, KeyboardInterrupt]


def test_an_error_that_an_interrupt_caused_is_reported_as_the_interrupt(monkeypatch, capsys):
    """CPython turns a KeyboardInterrupt raised while it formats an ImportError's message into
    ``TypeError: expected a message argument``, which escapes the ``except ImportError`` around
    an optional import (seen in ``ssl``, imported by pyarrow): with an interrupt requested, any
    error ends the command as the interrupt (status 130, one line); without one it is a defect."""
    from gridnav.app import cli, data

    def interrupted_import(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)  # the handler raises here
            time.sleep(0.05)
        except KeyboardInterrupt:
            raise TypeError("expected a message argument") from None

    monkeypatch.setattr(data, "cmd_info", interrupted_import)
    assert cli.main(["info", "x.parquet"]) == 130
    assert capsys.readouterr().err == "gridnav: interrupted\n"
    monkeypatch.setattr(data, "cmd_info", lambda args: [][0])
    with pytest.raises(IndexError):
        cli.main(["info", "x.parquet"])
