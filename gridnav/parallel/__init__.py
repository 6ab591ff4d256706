"""The executor seam: where gridnav fans work out (chunks of dataset runs, training jobs,
chunks of evaluation worlds), to its local process pool
(:class:`gridnav.parallel.processes.ProcessPool`, the datasets' default with several workers)
or to something else.

An executor is any object with

- ``parallelism``: how many jobs it runs at once (used to size chunks; results never depend on it);
- ``imap(fn, jobs, ordered=True)``: an iterator over ``fn(job)`` for every job, **in the order
  of ``jobs``**, whatever order they finish in (``ordered=False`` lets it yield them as they
  finish); closing the iterator early (an exception, Ctrl-C, SIGTERM in the CLI) cancels the
  jobs still running;
- ``close()``: release what the executor started.

``fn`` and the jobs must be picklable (module-level functions, plain data). The library's
functions take ``executor=None`` for the local one (:func:`local_or`: :class:`InProcess` for
one worker, else the local pool). :class:`gridnav.parallel.ray_executor.RayExecutor` runs the
jobs as Ray tasks; Ray is imported only when one is made, so this package is core (it imports
neither physics nor viz nor any third party).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator, Protocol, runtime_checkable

from ..errors import ExecutorError
from ..interrupts import deferred
from .processes import ProcessPool
from .ray_executor import RayExecutor

__all__ = ["ExecutorError", "Executor", "InProcess", "ProcessPool", "chunk_bounds", "connect_ray", "local_or",
           "RayExecutor"]


@runtime_checkable
class Executor(Protocol):
    parallelism: int

    def imap(self, fn: Callable[[Any], Any], jobs: Iterable, ordered: bool = True) -> Iterator: ...

    def close(self) -> None: ...


class InProcess:
    """The executor that runs each job here, in order, when its result is asked for."""

    parallelism = 1

    def imap(self, fn: Callable[[Any], Any], jobs: Iterable, ordered: bool = True) -> Iterator:
        return (fn(job) for job in jobs)

    def close(self) -> None:
        pass


@contextmanager
def local_or(executor: Executor | None, workers: int, **pool) -> Iterator[Executor]:
    """``executor`` itself (its owner closes it), or else the local executor for ``workers``:
    :class:`InProcess` for one, else a :class:`~gridnav.parallel.processes.ProcessPool`
    (``pool``: its keyword arguments), whose workers stop on leaving, whatever ends the block."""
    if executor is not None:
        yield executor
        return
    local = None
    try:
        with deferred():  # no interrupt between the workers' start and the name that stops them
            local = InProcess() if workers <= 1 else ProcessPool(workers, **pool)
        yield local
    finally:
        if local is not None:
            local.close()


def chunk_bounds(n: int, parallelism: int, minimum: int = 1, per_worker: int = 4,
                 maximum: int | None = None) -> list[tuple[int, int]]:
    """``[lo, hi)`` ranges covering ``0 .. n-1``: about ``per_worker`` chunks per worker, each of
    at least ``minimum`` (and at most ``maximum``) items."""
    size = max(minimum, -(-n // max(1, per_worker * parallelism)))
    if maximum is not None:
        size = min(size, maximum)
    return [(lo, min(lo + size, n)) for lo in range(0, n, size)]


def connect_ray(address: str, num_cpus: int | None = None) -> "Executor":
    """A :class:`~gridnav.parallel.ray_executor.RayExecutor` on ``address`` (``local`` starts a
    local instance with ``num_cpus`` CPUs; anything else is a cluster's ``HOST:PORT`` or ``auto``)."""
    return RayExecutor(address, num_cpus=num_cpus)
