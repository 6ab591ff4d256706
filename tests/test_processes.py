"""The local process pool (gridnav.parallel.processes): results in job order, a job's error
raised as itself, a dead worker reported, and a stop that cannot hang on a worker that is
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


def test_a_jobs_error_is_raised_as_itself_and_a_dead_worker_is_reported():
    with ProcessPool(2) as pool:
        with pytest.raises(ConfigError):
            list(pool.imap(_fails, range(10)))
    with ProcessPool(2) as pool:
        with pytest.raises(ExecutorError, match="exit status 7"):
            list(pool.imap(_dies, range(10)))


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
