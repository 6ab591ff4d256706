"""Jobs as Ray tasks: the one module of gridnav that imports ``ray`` (``pip install -e '.[ray]'``).

:class:`RayExecutor` submits each job as a ``ray.remote`` task (1 CPU each), keeps at most
``max_in_flight`` of them submitted (memory is bounded by the work in flight, not by the number
of jobs), and yields the results in submission order. Closing the iterator early (an exception,
Ctrl-C; the CLI turns SIGTERM into Ctrl-C) cancels the outstanding tasks with
``ray.cancel(..., force=True)``. A task's exception comes back as itself when it is a gridnav
error or an OSError (so the CLI prints the same one line as for a local run), anything else as one
:class:`~gridnav.parallel.ExecutorError` line naming the original type and message, never a
Ray traceback.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator

from ..errors import ExecutorError, GridnavError


def _ray():
    """The ``ray`` module, imported on first use (an ExecutorError with the install hint if absent)."""
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - the hint is the point
        raise ExecutorError("--ray needs Ray: pip install -e '.[ray]' (or pip install 'ray>=2.60')") from exc
    return ray


CONNECT_TIMEOUT = 60.0
"""Seconds a connection to a Ray cluster may take before it is given up."""

_PROBE = ("import logging, sys, ray; ray.init(address=sys.argv[1], include_dashboard=False, "
          "logging_level=logging.ERROR, log_to_driver=False); ray.shutdown()")


def _probe(address: str, timeout: float) -> None:
    """Join the cluster at ``address`` once in a child process, killed after ``timeout`` s:
    ``ray.init`` against something that answers but is no Ray retries inside Ray's C++ client
    for minutes, where no Python code runs to stop it. ConnectionError unless it joined."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE, address], capture_output=True, timeout=timeout,
                           start_new_session=True)
    except subprocess.TimeoutExpired:
        raise ConnectionError(f"no Ray cluster answered at {address} within {timeout:g} s") from None
    if r.returncode != 0:
        raise ConnectionError(f"Failed to connect to Ray cluster at {address}")


class RayExecutor:
    """An executor (:mod:`gridnav.parallel`) on a Ray cluster.

    ``address``: ``local`` starts a private local instance (``num_cpus`` CPUs, default all, no
    dashboard) that :meth:`close` shuts down; ``auto`` or ``HOST:PORT`` connects to a running
    cluster (``ray start --head``). If this process is already connected to Ray, that connection
    is used as it is and left open."""

    def __init__(self, address: str = "local", num_cpus: int | None = None, max_in_flight: int | None = None,
                 connect_timeout: float = CONNECT_TIMEOUT):
        self.address = address
        self._owned = False
        ray = _ray()
        t0 = time.perf_counter()
        if not ray.is_initialized():
            kw: dict[str, Any] = dict(include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
            handlers = _interrupt_handlers()
            try:
                if address == "local":
                    ray.init(num_cpus=num_cpus, **kw)
                else:
                    _check_reachable(address)
                    _probe(address, connect_timeout)
                    with _quiet_stderr():  # Ray's C++ client logs each retry on fd 2
                        ray.init(address=address, **kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ExecutorError(f"--ray: cannot connect to {address!r}: {_first_line(exc)}") from None
            finally:
                _restore(handlers)  # Ray's crash handler takes SIGTERM; the caller's own it again
            self._owned = True
        self.init_seconds = time.perf_counter() - t0
        """Seconds spent starting or joining Ray (0 when already connected)."""
        self.parallelism = max(1, int(ray.cluster_resources().get("CPU", 1)))
        """CPUs of the cluster: one task per CPU."""
        self.max_in_flight = max_in_flight or 2 * self.parallelism
        self._remote: dict[Callable, Any] = {}

    def _task(self, fn):
        if fn not in self._remote:
            self._remote[fn] = _ray().remote(num_cpus=1)(fn)
        return self._remote[fn]

    def imap(self, fn: Callable[[Any], Any], jobs: Iterable, ordered: bool = True) -> Iterator:
        """``fn(job)`` for every job as Ray tasks, yielded in the order of ``jobs`` (always:
        ``ordered`` is accepted for the protocol)."""
        task = self._task(fn)
        pending: deque = deque()
        jobs = iter(jobs)
        try:
            for job in jobs:
                pending.append(task.remote(job))
                if len(pending) >= self.max_in_flight:
                    yield _get(pending.popleft())
            while pending:
                yield _get(pending.popleft())
        finally:
            for ref in pending:  # only when stopped early: Ctrl-C, SIGTERM, an error
                try:
                    _ray().cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - best effort while unwinding
                    pass

    def close(self) -> None:
        """Shut down the local instance this executor started (a cluster stays up)."""
        ray = _ray()
        if self._owned and ray.is_initialized():
            ray.shutdown()
        self._owned = False

    def __enter__(self) -> "RayExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _interrupt_handlers() -> dict:
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore(handlers: dict) -> None:
    for sig, handler in handlers.items():
        if handler is not None:
            signal.signal(sig, handler)


@contextmanager
def _quiet_stderr():
    """File descriptor 2 to a scratch file for the block (Ray's C++ core writes its log lines
    there, past Python's logging), unless ``GRIDNAV_RAY_LOGS=1`` asks for them."""
    if os.environ.get("GRIDNAV_RAY_LOGS") == "1":
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with tempfile.TemporaryFile() as scratch:
            os.dup2(scratch.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
    finally:
        os.close(saved)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a ``HOST:PORT`` nothing listens on (ray.init would retry for minutes)."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or "://" in address or not port.isdigit():
        return  # "auto", ray://..., or something for ray.init to judge
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConnectionError(f"nothing answers at {address} ({exc.strerror or type(exc).__name__}); "
                              "start the head with `ray start --head`") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _get(ref):
    ray = _ray()
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause
        if isinstance(cause, (GridnavError, OSError)):
            raise cause from None  # the same error, the same line as a local run
        if isinstance(cause, BaseException) and not isinstance(cause, ray.exceptions.RayError):
            raise ExecutorError(f"a Ray task failed: {type(cause).__name__}: {_first_line(cause)}") from None
        raise ExecutorError(f"a Ray task failed: {_first_line(exc)}") from None
    except ray.exceptions.UnserializableException as exc:  # the error's own last line, without the trace
        lines = [ln for ln in exc._original_stack_trace.strip().splitlines() if ln.strip()]
        raise ExecutorError(f"a Ray task failed: {lines[-1].strip() if lines else 'an unpicklable exception'}") from None
    except ray.exceptions.RayError as exc:  # a lost worker or node, an object lost with it
        raise ExecutorError(f"Ray: {type(exc).__name__}: {_first_line(exc)}") from None
