"""The local process pool (gridnav.parallel.processes): results in job order (or as they finish,
a long job holding no other back), forked or spawned workers that leave interrupts to the
parent, a job's error raised as itself, a dead worker reported, and a stop that cannot hang on a worker that is
writing a result nobody reads (multiprocessing.Pool.terminate could: issue 11)."""

from __future__ import annotations

import os
import threading

import pytest

from gridnav.errors import ConfigError
from gridnav.parallel import ExecutorError
from gridnav.parallel.processes import ProcessPool


def _square(x):
    return x * x


def _big(x):  # far more than a pipe's 64 KiB buffer: the worker blocks in its write
    return bytes(8 << 20)


def _fails(x):
    if x == 3:
        raise ConfigError("x", x, "anything but 3")
    return x


def _dies(x):
    if x == 2:
        os._exit(7)
    return x


def _wait_or_touch(job):
    """("wait", path): return once path exists (or "timed out" after 30 s); ("touch", path): make
    it; ("short", path): return at once."""
    kind, path = job
    if kind == "touch":
        open(path, "w").close()
    if kind != "wait":
        return kind
    for _ in range(600):
        if os.path.exists(path):
            return kind
        threading.Event().wait(0.05)
    return "timed out"


def _reaped(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_results_come_in_job_order_whatever_the_worker_count():
    for workers in (1, 2, 3):
        with ProcessPool(workers, ahead=2) as pool:
            assert list(pool.imap(_square, range(40))) == [x * x for x in range(40)]


def test_unordered_results_come_as_they_finish_so_a_long_job_holds_none_back(tmp_path):
    # job 0 waits for a file that only the last job creates: in job order with a bounded window
    # the last job would never be sent; as they finish, the other worker runs every other job
    flag = str(tmp_path / "flag")
    jobs = [("wait", flag)] + [("short", flag)] * 7 + [("touch", flag)]
    with ProcessPool(2, ahead=1) as pool:
        got = list(pool.imap(_wait_or_touch, jobs, ordered=False))
    assert got == ["short"] * 7 + ["touch", "wait"]


def test_spawned_workers_compute_in_order_and_ignore_interrupts():
    import math
    import signal

    with ProcessPool(2, start="spawn") as pool:
        assert list(pool.imap(math.factorial, range(12))) == [math.factorial(x) for x in range(12)]
        assert list(pool.imap(signal.getsignal, [signal.SIGINT] * 4)) == [signal.SIG_IGN] * 4
    with pytest.raises(ConfigError, match="start"):
        ProcessPool(1, start="forkserver")


def test_a_jobs_error_is_raised_as_itself_and_a_dead_worker_is_reported():
    with ProcessPool(2) as pool:
        with pytest.raises(ConfigError):
            list(pool.imap(_fails, range(10)))
    with ProcessPool(2) as pool:
        with pytest.raises(ExecutorError, match="exit status 7"):
            list(pool.imap(_dies, range(10)))


def _echo(job):  # a result as large as the job: both directions of the pipe fill at once
    return bytes(len(job))


def test_large_jobs_and_large_results_at_once_do_not_deadlock():
    """The parent writing the next 2 MB job to a worker that is writing its 2 MB result: with the
    jobs written by the thread that reads the results, each waited for the other for ever."""
    out = []
    pool = ProcessPool(2, ahead=2)
    runner = threading.Thread(target=lambda: out.extend(len(r) for r in pool.imap(_echo, [bytes(2 << 20)] * 12)),
                              daemon=True)
    runner.start()
    runner.join(60)
    stuck = runner.is_alive()
    pool.close()
    assert not stuck, "the pool deadlocked"
    assert out == [2 << 20] * 12


def test_a_job_that_cannot_be_sent_is_raised_and_the_pool_stops():
    with ProcessPool(2) as pool:
        with pytest.raises(Exception, match="pickle"):
            list(pool.imap(_square, [1, 2, lambda: 3, 4]))


def test_stopping_while_workers_write_large_results_reaps_them_all():
    pool = ProcessPool(2, ahead=2)
    results = pool.imap(_big, range(8))
    assert len(next(results)) == 8 << 20
    pids = [p.pid for p in pool._procs]
    for _ in range(50):  # until both workers are blocked writing a result that nobody reads
        if all(_state(pid) == "S" for pid in pids):
            break
        threading.Event().wait(0.05)
    stopper = threading.Thread(target=lambda: (results.close(), pool.close()), daemon=True)
    stopper.start()
    stopper.join(30)
    assert not stopper.is_alive(), "the pool did not stop"
    assert all(_reaped(pid) for pid in pids)


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "?"


def test_an_interrupt_while_the_workers_fork_stops_and_reaps_them(monkeypatch):
    # The signal lands while the pool forks (SIGINT is blocked then) and is raised when the mask
    # is put back: raised outside the start's `try`, it left the workers to die unreaped.
    import signal

    from gridnav import interrupts

    forked = []
    real_fork = os.fork

    def fork_then_signal():
        pid = real_fork()
        if pid:  # the parent: SIGINT to ourselves, pending until the mask is put back
            forked.append(pid)
            os.kill(os.getpid(), signal.SIGINT)
        return pid

    previous = interrupts.install()
    try:
        monkeypatch.setattr(os, "fork", fork_then_signal)
        with pytest.raises(KeyboardInterrupt):
            ProcessPool(2)
    finally:
        monkeypatch.undo()
        interrupts.restore(previous)
    assert len(forked) == 2
    for pid in forked:
        with pytest.raises(ChildProcessError):  # already reaped by the pool's close
            os.waitpid(pid, os.WNOHANG)
