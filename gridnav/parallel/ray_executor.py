"""Jobs as Ray tasks: the one module of gridnav that imports ``ray`` (``pip install -e '.[ray]'``).

:class:`RayExecutor` submits each job as a ``ray.remote`` task (1 CPU each), keeps at most
``max_in_flight`` of them submitted (memory is bounded by the work in flight, not by the number
of jobs), and yields the results in submission order. Closing the iterator early (an exception,
Ctrl-C; the CLI turns SIGTERM into Ctrl-C) cancels the outstanding tasks with
``ray.cancel(..., force=True)``. A task's exception comes back as itself when it is a gridnav
error or an OSError (so the CLI prints the same one line as for a local run), anything else as one
:class:`~gridnav.parallel.ExecutorError` line naming the original type and message, never a
Ray traceback. Every result a task sends back is checked before it is yielded, as files are
(:func:`check_result`: types, sizes, dtypes, finite values, and for gridnav's own job functions
the shape of what they return): a malformed one is one :class:`~gridnav.parallel.ExecutorError`.

A local instance (``address="local"``) shares the fate of the process that started it: a small
reaper process, started before Ray, keeps the ids of Ray's processes (those ``ray.init``
started and their descendants: raylet, GCS, agents, workers) and kills them all when this
process goes away, however it ends (``kill -9`` included: its pipe from this process closes).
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
from pathlib import Path
from collections import deque
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from ..columns import dtypes as column_dtypes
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




def _children() -> set[int]:
    """Ids of this process's children (Linux /proc; empty elsewhere)."""
    out: set[int] = set()
    try:
        for task in os.listdir(f"/proc/{os.getpid()}/task"):
            with open(f"/proc/{os.getpid()}/task/{task}/children") as f:
                out.update(int(c) for c in f.read().split())
    except OSError:
        pass
    return out


class _Reaper:
    """The process that kills a local Ray instance's processes once the pipe from this process
    closes: at :meth:`finish`, or when this process dies (Linux; elsewhere it does nothing)."""

    def __init__(self):
        self.proc = None
        self._before = _children()
        if not os.path.isdir(f"/proc/{os.getpid()}/task"):
            return
        try:
            self.proc = subprocess.Popen([sys.executable, "-I", str(Path(__file__).with_name("_reaper.py"))],
                                         stdin=subprocess.PIPE,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                         start_new_session=True)  # a Ctrl-C to the terminal's group skips it
        except OSError:
            self.proc = None

    def watch_new_children(self) -> None:
        """Hand the reaper the children started since it was made (Ray's: raylet, GCS, ...)."""
        if self.proc is None:
            return
        new = _children() - self._before - {self.proc.pid}
        try:
            self.proc.stdin.write(("".join(f"{p}\n" for p in sorted(new))).encode())
            self.proc.stdin.flush()
        except OSError:
            pass

    def finish(self, timeout: float = 2.0) -> None:
        """Close the pipe: the reaper kills what is left of Ray's processes and exits."""
        if self.proc is None:
            return
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        self.proc = None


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
        self._reaper: _Reaper | None = None
        ray = _ray()
        t0 = time.perf_counter()
        if not ray.is_initialized():
            kw: dict[str, Any] = dict(include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
            handlers = _interrupt_handlers()
            try:
                if address == "local":
                    self._reaper = _Reaper()  # before Ray starts: no moment where Ray's processes are unwatched
                    try:
                        ray.init(num_cpus=num_cpus, **kw)
                    finally:
                        self._reaper.watch_new_children()
                else:
                    _check_reachable(address)
                    _probe(address, connect_timeout)
                    with _quiet_stderr():  # Ray's C++ client logs each retry on fd 2
                        ray.init(address=address, **kw)
            except BaseException as exc:
                if self._reaper is not None:
                    self._reaper.finish()
                if not isinstance(exc, (ConnectionError, RuntimeError, ValueError)):
                    raise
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
        ``ordered`` is accepted for the protocol), each checked by :func:`check_result` first."""
        task = self._task(fn)
        pending: deque = deque()
        jobs = iter(jobs)
        try:
            for job in jobs:
                pending.append((task.remote(job), job))
                if len(pending) >= self.max_in_flight:
                    ref, sent = pending.popleft()
                    yield check_result(fn, sent, _get(ref))
            while pending:
                ref, sent = pending.popleft()
                yield check_result(fn, sent, _get(ref))
        finally:
            for ref, _ in pending:  # only when stopped early: Ctrl-C, SIGTERM, an error
                try:
                    _ray().cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - best effort while unwinding
                    pass

    def close(self, abort: bool = False) -> None:
        """Shut down the local instance this executor started (a cluster stays up). ``abort``
        (an interrupt or an error is unwinding): this process leaves Ray at once and its
        processes are killed, instead of Ray's graceful shutdown (~1.6 s, a second per process
        that is slow to stop)."""
        ray = _ray()
        try:
            if self._owned and ray.is_initialized():
                _shutdown_now(ray) if abort else ray.shutdown()
        finally:
            self._owned = False
            if self._reaper is not None:  # whatever outlived the shutdown (Ray's agents linger ~60 s)
                self._reaper.finish()
                self._reaper = None

    def __enter__(self) -> "RayExecutor":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(abort=exc_type is not None)


def _shutdown_now(ray) -> None:
    """Disconnect this driver from its local instance, then kill the instance's processes
    (SIGKILL, no waiting): the driver must leave first, else its core worker spends seconds
    reporting the lost tasks on stderr. Ray's graceful shutdown if its internals differ."""
    worker = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(worker, "_global_node", None)
    if node is None or not hasattr(node, "kill_all_processes"):
        ray.shutdown()
        return
    worker._global_node = None  # ray.shutdown() now only disconnects
    try:
        ray.shutdown()
    finally:
        node.kill_all_processes(check_alive=False, allow_graceful=False)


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


# ----------------------------------------------------------------------------- results

MAX_RESULT_ITEMS = 10**8
"""The most numbers (array elements, list items) one task's result may hold."""

MAX_RESULT_DEPTH = 64
"""The deepest nesting of containers a task's result may have."""


class _Malformed(Exception):
    pass


def check_result(fn: Callable, job: Any, value: Any) -> Any:
    """``value``, what ``fn(job)`` returned in a Ray task, once it passed the checks a file
    gets: every part of a type gridnav returns (numbers, strings, lists, dicts, dataclasses,
    numeric numpy arrays and frames, torch tensors), at most :data:`MAX_RESULT_ITEMS` numbers
    and :data:`MAX_RESULT_DEPTH` levels, no NaN in an array; for gridnav's own job functions
    (:data:`RESULT_CHECKS`) also the shape of what they return. ExecutorError (one line) if not."""
    name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', '?')}"
    try:
        _walk(value, [0], 0)
        specific = RESULT_CHECKS.get(name)
        if specific is not None:
            specific(job, value)
    except _Malformed as exc:
        raise ExecutorError(f"a Ray task ({name.rpartition('.')[2]}) sent back a malformed result: {exc}") from None
    return value


def _walk(v: Any, count: list, depth: int) -> None:
    if depth > MAX_RESULT_DEPTH:
        raise _Malformed(f"nested more than {MAX_RESULT_DEPTH} deep")
    count[0] += 1
    if count[0] > MAX_RESULT_ITEMS:
        raise _Malformed(f"more than {MAX_RESULT_ITEMS:,} items")
    if v is None or isinstance(v, (bool, int, float, complex, str, bytes, np.generic)):
        if isinstance(v, (np.generic,)) and not isinstance(v, (np.number, np.bool_)):
            raise _Malformed(f"a numpy {v.dtype} scalar")
        return
    if isinstance(v, np.ndarray):
        _array(v, count)
        return
    module = type(v).__module__.partition(".")[0]
    if module == "pandas":
        if type(v).__name__ == "DataFrame":
            for c in v.columns:
                _array(v[c].to_numpy(), count, f"column {c!r}")
            return
        if type(v).__name__ == "Series":
            _array(v.to_numpy(), count)
            return
        raise _Malformed(f"a pandas {type(v).__name__}")
    if module == "torch" and type(v).__name__ in ("Tensor", "Parameter"):
        _array(v.detach().cpu().numpy(), count)
        return
    if any(c.__module__ == "torch.nn.modules.module" and c.__name__ == "Module" for c in type(v).__mro__):
        for x in v.state_dict().values():  # a network: its tensors (a gridnav net's own fields are plain data)
            _array(x.detach().cpu().numpy(), count)
        return
    if isinstance(v, dict):
        for k, x in v.items():
            _walk(k, count, depth + 1)
            _walk(x, count, depth + 1)
        return
    if isinstance(v, (list, tuple, set, frozenset, deque)):
        for x in v:
            _walk(x, count, depth + 1)
        return
    if module in ("gridnav", "physics") and hasattr(v, "__dict__"):  # gridnav's own records (dataclasses)
        for x in vars(v).values():
            _walk(x, count, depth + 1)
        return
    raise _Malformed(f"a {type(v).__module__}.{type(v).__qualname__}, which no gridnav job returns")


def _array(a: np.ndarray, count: list, what: str = "an array") -> None:
    if a.dtype.kind not in "biuf":
        raise _Malformed(f"{what} of dtype {a.dtype}")
    count[0] += a.size
    if count[0] > MAX_RESULT_ITEMS:
        raise _Malformed(f"more than {MAX_RESULT_ITEMS:,} items")
    if a.dtype.kind == "f" and np.isnan(a).any():
        raise _Malformed(f"{what} holds NaN")


def _check_chunk(job, df) -> None:
    """``gridnav.dataset._chunk_job((config, lo, hi))``: the rows of runs lo..hi-1, the
    dataset's columns and dtypes, finite, at most one row per cell of each run."""
    config, lo, hi = job
    if type(df).__name__ != "DataFrame":
        raise _Malformed(f"a {type(df).__name__}, not a DataFrame of dataset rows")
    want = column_dtypes(config.rays)
    missing = [c for c in want if c not in df.columns and c != "timestamp"]
    extra = [c for c in df.columns if c not in want]
    if missing or extra:
        raise _Malformed(f"column {(missing or extra)[0]!r} {'missing' if missing else 'unknown'}")
    for c in df.columns:
        if str(df[c].dtype) != want[c]:
            raise _Malformed(f"column {c!r} is {df[c].dtype}, not {want[c]}")
        if df[c].dtype.kind == "f" and not np.isfinite(df[c].to_numpy()).all():
            raise _Malformed(f"column {c!r} holds a value that is not finite")
    if len(df) > (hi - lo) * config.world.size ** 2:
        raise _Malformed(f"{len(df):,} rows for {hi - lo} runs of {config.world.size}x{config.world.size}")
    runs = df["run_id"].to_numpy()
    if len(runs) and (runs.min() < lo or runs.max() >= hi):
        raise _Malformed(f"run_id outside {lo}..{hi - 1}")


def _check_episodes(job, episodes) -> None:
    """``gridnav.evaluate._episodes_job``: one Episode per world sent, each consistent."""
    worlds = job[1]
    if not isinstance(episodes, list) or len(episodes) != len(worlds):
        raise _Malformed(f"{type(episodes).__name__} of {len(episodes) if hasattr(episodes, '__len__') else '?'} "
                         f"items for {len(worlds)} worlds")
    for i, e in enumerate(episodes):
        if type(e).__qualname__ != "Episode" or type(e).__module__ != "gridnav.evaluate":
            raise _Malformed(f"item {i} is a {type(e).__name__}, not an Episode")
        if not (isinstance(e.actions, list) and len(e.cells) == len(e.actions) + 1 == len(e.statuses) + 1
                and all(isinstance(a, (int, np.integer)) and 0 <= a < 8 for a in e.actions)
                and isinstance(e.outcome, str)):
            raise _Malformed(f"episode {i} is inconsistent (cells, actions and statuses do not match)")


def _check_record(job, record) -> None:
    """``gridnav.experiments.jobs._run_job_alone``: a result record with its accuracies in [0, 1]."""
    if not isinstance(record, dict):
        raise _Malformed(f"a {type(record).__name__}, not a result record")
    for key in ("accuracy", "optimal_move_accuracy"):
        v = record.get(key)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0.0 <= v <= 1.0:
            raise _Malformed(f"{key} {v!r} is not a number in [0, 1]")


RESULT_CHECKS: dict[str, Callable[[Any, Any], None]] = {
    "gridnav.dataset._chunk_job": _check_chunk,
    "gridnav.evaluate._episodes_job": _check_episodes,
    "gridnav.experiments.jobs._run_job_alone": _check_record,
}
"""The job functions gridnav sends to Ray, by qualified name, and the check of what each returns."""
