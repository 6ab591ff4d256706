"""The local process pool: an executor (:mod:`gridnav.parallel`) of forked worker processes.

Each worker has a pipe of its own to the parent and no lock is shared between processes, so
stopping the pool at any moment (Ctrl-C, SIGTERM, an exception) kills its workers at once and
can neither deadlock nor lose a result. ``multiprocessing.Pool`` could: its ``terminate()``
stops the thread that reads results before the workers, so a worker still writing a large
result (a chunk's frame, megabytes) fills the result pipe while holding the lock that the
parent then needs to post its own sentinel, and the parent waits forever (CPython issues
#96995 and #73945, both open; 1 in ~100 interrupted 2-worker ``generate`` runs hung 30 s).

Jobs are written to a worker's pipe by a thread of the parent's own (one per worker), never by
the thread that reads the results: a worker blocked writing a large result waits for the parent
to read it, and a parent blocked writing the next large job to that worker would wait for it
for ever (seen with 1 MB jobs and results, and with `generate --map` on a 512 x 512 map).

Jobs go to whichever worker has the fewest jobs outstanding; at most ``ahead`` jobs per worker
are submitted and not yet consumed, so memory is bounded by the work in flight; results come
back in the order of the jobs, so they never depend on the number of workers (``ordered=False``:
as they finish, for jobs of very different lengths whose caller sorts them itself).

The parent owns interrupts: a worker ignores SIGINT (Ctrl-C reaches the whole process group;
the parent stops the pool), and on Linux a worker whose parent dies is sent SIGTERM rather than
left computing.
"""

from __future__ import annotations

import multiprocessing
import queue
import signal
import threading
from collections import deque
from multiprocessing.connection import wait
from typing import Any, Callable, Iterable, Iterator

from ..errors import ConfigError, ExecutorError
from ..interrupts import SIGNALS, deferred
from ..interrupts import check as check_interrupt

POLL_SECONDS = 0.1
"""How long the parent waits for a result between two checks for an interrupt whose
KeyboardInterrupt was swallowed (:func:`gridnav.interrupts.check`)."""


def _worker_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)  # blocked by the parent while it started us


def _serve(conn, others, initializer) -> None:
    """A worker's loop: ``(fn, job)`` in, ``(True, fn(job))`` or ``(False, exception)`` out,
    until ``None`` or the parent's end of the pipe closes."""
    for c in others:  # the parent's ends of this and earlier workers' pipes: EOF when it exits
        c.close()
    _worker_signals()
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, job = msg
        try:
            reply = (True, fn(job))
        except Exception as exc:  # the parent raises it (a gridnav error stays one line)
            reply = (False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception
            conn.send((False, ExecutorError(f"a worker could not send its result: {type(exc).__name__}: {exc}")))


class _Feeder(threading.Thread):
    """Writes the jobs put to it to a worker's pipe, in order (see the module docstring); a
    failed write is kept in ``error`` and ends it."""

    def __init__(self, conn):
        super().__init__(daemon=True)
        self.conn, self.jobs, self.error = conn, queue.SimpleQueue(), None
        self.start()

    def run(self) -> None:
        while (msg := self.jobs.get()) is not None:
            try:
                self.conn.send(msg)
            except BaseException as exc:  # the worker is gone, or the job cannot be pickled
                self.error = exc
                return

    def stop(self) -> None:
        self.jobs.put(None)


class ProcessPool:
    """``workers`` forked processes (``start="spawn"``: fresh interpreters, for work such as
    torch or OpenMP models that must not inherit the parent's threads; spawn also where fork is
    missing). ``initializer`` runs in each worker first. Use as a context manager, or call
    :meth:`close`."""

    def __init__(self, workers: int, initializer: Callable[[], None] | None = None, ahead: int = 2,
                 start: str = "fork"):
        if start not in ("fork", "spawn"):
            raise ConfigError("start", start, "'fork' or 'spawn'")
        fork = start == "fork" and "fork" in multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if fork else "spawn")
        self.parallelism = max(1, int(workers))
        self.ahead = max(1, int(ahead))
        self._procs: list = []
        self._conns: list = []
        self._feeders: list[_Feeder] = []
        # Interrupts are blocked while the workers fork, so that a worker never starts with the
        # parent's handler (its KeyboardInterrupt would print a traceback; the initializer
        # unblocks them). Another thread of the parent can still take the signal, so the forks
        # are also a `deferred` section: no worker is left unrecorded. An interrupt received
        # meanwhile is raised when the mask is put back, inside the `try`, so that the workers
        # are then stopped and reaped (raised in a `finally`, it left them to die unreaped).
        held = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
        try:
            with deferred():
                for _ in range(self.parallelism):
                    parent, child = ctx.Pipe()
                    self._conns.append(parent)
                    others = list(self._conns) if fork else []  # a spawned worker inherits no fds
                    proc = ctx.Process(target=_serve, args=(child, others, initializer), daemon=True)
                    self._procs.append(proc)
                    proc.start()
                    child.close()
                    self._feeders.append(_Feeder(parent))
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        except BaseException:
            try:
                self.close()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
            raise

    def imap(self, fn: Callable[[Any], Any], jobs: Iterable, ordered: bool = True) -> Iterator:
        """``fn(job)`` for every job, in the order of ``jobs`` (``ordered=False``: in the order
        they finish, each worker holding at most ``ahead`` jobs, so a long job never holds the
        others back); a job's exception is raised here. Closing the iterator early leaves the
        workers to :meth:`close`."""
        jobs = iter(jobs)
        queued: list[deque] = [deque() for _ in self._conns]  # job numbers each worker holds
        done: dict[int, Any] = {}
        submitted = consumed = 0
        exhausted = False
        limit = self.ahead * len(self._conns)
        while True:
            while not exhausted and submitted - (consumed if ordered else consumed + len(done)) < limit:
                job = next(jobs, _END)
                if job is _END:
                    exhausted = True
                    break
                w = min(range(len(queued)), key=lambda i: len(queued[i]))
                self._feeders[w].jobs.put((fn, job))
                queued[w].append(submitted)
                submitted += 1
            if consumed == submitted:
                return
            while (consumed not in done) if ordered else not done:
                busy = [self._conns[w] for w in range(len(queued)) if queued[w]]
                for conn in wait(busy, POLL_SECONDS):
                    w = self._conns.index(conn)
                    try:
                        ok, value = conn.recv()
                    except (EOFError, OSError):
                        raise self._failed(w) from None
                    if not ok:
                        raise value
                    done[queued[w].popleft()] = value
                for w in range(len(queued)):
                    if queued[w] and self._feeders[w].error is not None:
                        raise self._failed(w)
                check_interrupt()
            yield done.pop(consumed if ordered else next(iter(done)))
            consumed += 1

    def _failed(self, w: int) -> BaseException:
        """Why worker ``w`` cannot go on: a job its feeder could not pickle (that error), else
        its death."""
        err = self._feeders[w].error
        if err is not None and not isinstance(err, OSError):
            return err
        return self._died(w)

    def _died(self, w: int) -> ExecutorError:
        proc = self._procs[w]
        proc.join(1.0)  # its status, if it is reaped in time
        return ExecutorError(f"a worker process died (exit status {proc.exitcode})")

    def close(self) -> None:
        """Stop the workers now (SIGKILL: no lock is shared, so nothing can be left held) and
        reap them; an interrupt meanwhile is raised once they are all gone."""
        with deferred():
            for proc in self._procs:
                if proc.pid is not None and proc.exitcode is None:
                    proc.kill()
            for proc in self._procs:
                if proc.pid is not None:
                    proc.join()
            for feeder in self._feeders:  # a write in flight fails: its worker is gone
                feeder.stop()
            for feeder in self._feeders:
                feeder.join(1.0)
            for conn in self._conns:
                conn.close()
            self._procs, self._conns, self._feeders = [], [], []

    def __enter__(self) -> "ProcessPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_END = object()
