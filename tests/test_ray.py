"""Scale-out on Ray: one real local Ray instance (2 CPUs) for the whole module; every result
through it must equal the local pool's, bit for bit."""

from __future__ import annotations

import ast
from dataclasses import replace
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gridnav.dataset import DatasetConfig, generate_dataset, load_dataset, preset
from gridnav.errors import ConfigError
from gridnav.evaluate import EvalConfig, ExpertPolicy, ModelPolicy, RandomPolicy, evaluate
from gridnav.parallel import ExecutorError

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[1]
TIMING = ("fit_seconds", "predict_seconds", "fit_cpu_seconds", "predict_cpu_seconds")


@pytest.fixture(scope="module")
def cluster():
    """(address, executor) of a local Ray instance with 2 CPUs, shut down after the module."""
    from gridnav.parallel.ray_executor import RayExecutor

    ctx = ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        executor = RayExecutor("local")  # joins the connection above and leaves it open
        assert executor.parallelism == 2
        yield ctx.address_info["address"], executor
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def paper3k():
    return generate_dataset(preset("paper-3k"))


def test_paper_3k_through_ray_equals_the_local_pool(cluster, paper3k, tmp_path):
    from gridnav.app.cli import main

    address, executor = cluster
    pooled = generate_dataset(replace(preset("paper-3k"), workers=2))  # the preset's expert, 2 processes
    pd.testing.assert_frame_equal(pooled, paper3k)
    out = tmp_path / "p3k.parquet"
    assert main(["generate", "--preset", "paper-3k", "--out", str(out), "--ray", address]) == 0
    through_ray = load_dataset(out)
    assert len(through_ray) == len(paper3k) > 30000
    pd.testing.assert_frame_equal(through_ray, paper3k, check_like=False)
    # and more chunks than workers, smaller than the local pool's: the table cannot change
    small = generate_dataset(DatasetConfig(runs=1000, seed=7), executor=executor)
    pd.testing.assert_frame_equal(small, generate_dataset(DatasetConfig(runs=1000, seed=7)))


def test_a_table3_model_column_through_ray_equals_local(cluster, tmp_path):
    from gridnav.experiments.reproduce import run_table3

    _, executor = cluster
    kw = dict(models=("nb",), splits=("row",), sensitivity=False)
    local = run_table3(tmp_path / "data", workers=1, **kw)
    remote = run_table3(tmp_path / "data", executor=executor, **kw)
    strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMING} for r in rs]  # noqa: E731
    assert len(local["records"]) == 4  # the four dataset columns of Table 3
    assert strip(remote["records"]) == strip(local["records"])
    assert {r["dataset"] for r in local["records"]} == {"paper-3k", "paper-10k", "paper-10k-3walls"}
    assert remote["workers"] == 2


def _same_episodes(a, b):
    assert [e.actions for e in a] == [e.actions for e in b]
    assert [e.outcome for e in a] == [e.outcome for e in b]
    assert [e.cells for e in a] == [e.cells for e in b]


def test_evaluation_through_ray_equals_local(cluster, paper3k):
    from gridnav.models import fit_model, make_model
    from gridnav.features import feature_matrix

    _, executor = cluster
    model = fit_model(make_model("nb"), feature_matrix(paper3k, "dist+dir"), paper3k["action"].to_numpy())
    for policy in (ModelPolicy(model, "dist+dir"), RandomPolicy(3)):
        here, eps_here = evaluate(policy, worlds=150, seed=11)
        there, eps_there = evaluate(policy, worlds=150, seed=11, executor=executor)  # 5 chunks of 32
        assert there == here
        _same_episodes(eps_there, eps_here)
    assert len({e.outcome for e in eps_here}) > 1  # the random policy: a mix, not one outcome


def test_physics_evaluation_through_ray_equals_local(cluster):
    """The physics backend's factory travels with the chunk (the workers never imported physics),
    and each world keeps its global index, so its sensor-noise stream is the local run's."""
    import physics

    _, executor = cluster
    config = EvalConfig(backend="physics", diagonal="no-corner-cut", options=physics.PhysicsConfig(sensor_noise_std=0.2))
    from gridnav.world import WorldConfig

    world = WorldConfig(size=12, diagonal="no-corner-cut", min_start_goal_distance=5.0)
    here, eps_here = evaluate(ExpertPolicy(), world, 40, seed=2, config=config)
    there, eps_there = evaluate(ExpertPolicy(), world, 40, seed=2, config=config, executor=executor)
    assert there == here
    _same_episodes(eps_there, eps_here)
    assert [e.positions for e in eps_there] == [e.positions for e in eps_here]
    noisy = [np.concatenate(e.sensors) for e in eps_here]
    assert [np.concatenate(e.sensors).tolist() for e in eps_there] == [n.tolist() for n in noisy]
    assert any(np.any(n != np.round(n)) for n in noisy)  # the noise is really there


def test_dagger_through_ray_equals_local(cluster):
    from gridnav.dagger import DaggerConfig, DatasetLearner, dagger
    from gridnav.models import make_model

    _, executor = cluster
    config = DaggerConfig(train=DatasetConfig(runs=120, seed=4), iterations=1, eval_worlds=64, seed=4)
    learner = DatasetLearner(lambda: make_model("nb"), "dist+dir")
    here = dagger(learner, config)
    there = dagger(learner, config, executor=executor)
    assert [(i.rows, i.summary) for i in there] == [(i.rows, i.summary) for i in here]
    assert here[1].rows > here[0].rows


def test_a_failing_task_is_one_line_exit_2_and_leaves_no_file(cluster, tmp_path, capsys):
    from gridnav.app.cli import main

    address, _ = cluster
    argv = ["generate", "--runs", "3", "--obstacle-prob", "1.0", "--seed", "1"]
    assert main(argv + ["--out", str(tmp_path / "local.parquet")]) == 2
    local_err = capsys.readouterr().err
    out = tmp_path / "ray.parquet"
    assert main(argv + ["--out", str(out), "--ray", address]) == 2
    err = capsys.readouterr().err
    assert err == local_err and err.startswith("gridnav: error: run 0: ") and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_task_exceptions_come_back_as_one_line(cluster):
    _, executor = cluster

    def bad_config(x):
        raise ConfigError("runs", x, "an integer >= 1")

    def bug(x):
        raise ValueError(f"boom {x}\nsecond line")

    with pytest.raises(ConfigError) as info:
        list(executor.imap(bad_config, [-1]))
    assert str(info.value) == str(ConfigError("runs", -1, "an integer >= 1"))
    with pytest.raises(ExecutorError) as info:
        list(executor.imap(bug, [1, 2]))
    assert str(info.value) == "a Ray task failed: ValueError: boom 1"

    class Odd(Exception):  # cannot be rebuilt from its args: Ray cannot send it back as itself
        def __init__(self, a, b):
            super().__init__(f"odd {a} {b}")

    def odd(x):
        raise Odd(x, 2)

    with pytest.raises(ExecutorError) as info:
        list(executor.imap(odd, [1]))
    assert str(info.value).startswith("a Ray task failed: ") and str(info.value).endswith("Odd: odd 1 2")
    assert "\n" not in str(info.value)


def test_results_come_in_submission_order_with_a_bounded_window(cluster):
    import time

    from gridnav.parallel.ray_executor import RayExecutor

    _, executor = cluster
    small = RayExecutor("local", max_in_flight=3)

    def slow_first(x):
        time.sleep(0.3 if x == 0 else 0.0)
        return x * x

    assert list(small.imap(slow_first, range(10))) == [x * x for x in range(10)]
    small.close()
    assert ray.is_initialized()  # it joined the module's instance, so it leaves it running


@pytest.mark.stress  # one CPU stayed held 30 s after the cancel in 1 of several runs (a fresh clone's CI
# run); kept out of the default run until that is understood. Run: pytest -m stress tests/test_ray.py
def test_stopping_early_cancels_the_tasks_in_flight(cluster):
    """Closing the iterator (what Ctrl-C does) frees the CPUs at once, not after the tasks' 60 s."""
    import time

    _, executor = cluster

    def sleepy(x):
        time.sleep(0 if x == 0 else 60)
        return x

    results = executor.imap(sleepy, range(8))
    assert next(results) == 0  # by now the window (4 tasks) is submitted and running
    results.close()
    deadline = time.monotonic() + 30
    while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ray.available_resources().get("CPU", 0) == 2


def test_bad_address_is_one_line():
    """Only when no instance is connected does the address matter; run it apart."""
    code = ("import sys; from gridnav.app.cli import main; "
            "sys.exit(main(['generate', '--runs', '5', '--out', sys.argv[1], '--ray', '127.0.0.1:1']))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", code, "/tmp/gridnav-never.parquet"], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("gridnav:")]
    assert lines and lines[-1].startswith("gridnav: error: --ray: cannot connect to '127.0.0.1:1'")


def test_an_address_that_answers_but_is_not_ray_is_one_line_within_the_timeout():
    """Something listens at the address but speaks no Ray: Ray's own client would retry for
    minutes, printing its C++ log lines; gridnav gives up after the connect timeout, in one line,
    with nothing of Ray's on stderr and no Ray process left."""
    code = """
import socket, sys, threading, time
from gridnav.parallel.ray_executor import RayExecutor
from gridnav.errors import ExecutorError
srv = socket.socket(); srv.bind(("127.0.0.1", 0)); srv.listen(16)
def serve():
    while True:
        c, _ = srv.accept(); c.sendall(b"HTTP/1.1 404 Not Found\\r\\n\\r\\n"); c.close()
threading.Thread(target=serve, daemon=True).start()
t0 = time.monotonic()
try:
    RayExecutor(f"127.0.0.1:{srv.getsockname()[1]}", connect_timeout=3)
except ExecutorError as e:
    print(f"{time.monotonic() - t0:.1f} {e}")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert r.returncode == 0, r.stderr
    seconds, _, message = r.stdout.strip().partition(" ")
    assert float(seconds) < 15 and message.startswith("--ray: cannot connect to '127.0.0.1:"), r.stdout
    assert "within 3 s" in message and r.stderr == "", r.stderr


def test_without_the_flag_ray_is_never_imported(tmp_path):
    code = ("import sys; from gridnav.app.cli import main; "
            "assert main(['generate', '--runs', '20', '--workers', '2', '--out', sys.argv[1]]) == 0; "
            "assert main(['evaluate', '--policy', 'random', '--worlds', '5']) == 0; "
            "print('ray' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "d.parquet")], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "False"  # ray_executor imports ray only when an executor is made


def test_only_the_ray_executor_imports_ray():
    from tests.test_layers import _module_name, imported_names

    found = []
    for pkg in ("gridnav", "physics", "viz"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            module, is_pkg = _module_name(ROOT, path)
            tree = ast.parse(path.read_text(encoding="utf-8"))
            if any(n == "ray" or n.startswith("ray.") for _, n in imported_names(tree, module, is_pkg)):
                found.append(module)
    assert found == ["gridnav.parallel.ray_executor"]


def test_rl_through_ray_equals_local(cluster, tmp_path):
    """`gridnav rl --ray`: one Ray task trains the same seeded policy as the local run."""
    from safetensors.numpy import load_file

    from gridnav.app.cli import main

    address, _ = cluster
    here, there = tmp_path / "here", tmp_path / "there"
    assert main(["rl", "--algo", "ppo", "--steps", "512", "--seed", "3", "--out", str(here)]) == 0
    assert main(["rl", "--algo", "ppo", "--steps", "512", "--seed", "3", "--out", str(there), "--ray", address]) == 0
    a, b = load_file(here / "policy.safetensors"), load_file(there / "policy.safetensors")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert (here / "curve.json").read_text() == (there / "curve.json").read_text()


# ----------------------------------------------------------------------------- results checked; nothing left running

def test_a_malformed_task_result_is_one_executor_error(cluster):
    """Real Ray tasks that send back what no gridnav job returns: each one ExecutorError line."""
    _, executor = cluster

    def bad(kind):
        import numpy as np

        if kind == "object":
            return object()
        if kind == "nan":
            return {"accuracy": np.array([0.5, np.nan])}
        if kind == "strings":
            return np.array(["a", "b"])
        if kind == "deep":
            v = []
            for _ in range(100):
                v = [v]
            return v
        return kind

    assert list(executor.imap(bad, ["fine"])) == ["fine"]
    for kind, words in (("object", "builtins.object"), ("nan", "NaN"), ("strings", "dtype <U1"), ("deep", "deep")):
        with pytest.raises(ExecutorError) as info:
            list(executor.imap(bad, [kind]))
        message = str(info.value)
        assert message.startswith("a Ray task (") and "malformed result" in message and words in message, message
        assert "\n" not in message


@pytest.mark.parametrize("corruption, words", [
    ("float-sensor", "column 'sensor_0' is float64, not int16"),
    ("nan-distance", "column 'distance_to_goal' holds NaN"),
    ("foreign-run", "run_id outside 0.."),
    ("extra-column", "column 'junk' unknown"),
    ("not-a-frame", "not a DataFrame"),
])
def test_a_dataset_chunk_malformed_by_its_task_is_one_line_exit_2_and_no_file(cluster, tmp_path, capsys,
                                                                             monkeypatch, corruption, words):
    """`generate --ray`: a chunk that comes back wrong (its dtypes, values, runs or type) is one
    line, exit 2, no file: checked as a dataset file's columns are, before it is written."""
    import gridnav.dataset as dataset
    from gridnav.app.cli import main
    from gridnav.parallel.ray_executor import RESULT_CHECKS

    real = dataset._chunk_job

    def corrupt(job):  # a closure: Ray ships it by value, so the task runs this very code
        df = real(job)
        if corruption == "float-sensor":
            df["sensor_0"] = df["sensor_0"].astype("float64")
        elif corruption == "nan-distance":
            df.loc[0, "distance_to_goal"] = float("nan")
        elif corruption == "foreign-run":
            df["run_id"] = df["run_id"] + 10**6
        elif corruption == "extra-column":
            df["junk"] = 1
        else:
            return df.to_dict()
        return df

    monkeypatch.setattr(dataset, "_chunk_job", corrupt)
    monkeypatch.setitem(RESULT_CHECKS, f"{corrupt.__module__}.{corrupt.__qualname__}",
                        RESULT_CHECKS["gridnav.dataset._chunk_job"])
    address, _ = cluster
    out = tmp_path / "d.parquet"
    assert main(["generate", "--runs", "40", "--seed", "1", "--out", str(out), "--ray", address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gridnav: error: a Ray task (") and words in err, err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []


def _ray_run_with_tasks_running(tmp_path):
    """A `generate --ray local` run in its own session, once its Ray tasks run: (process, the
    ids and start times of its descendants, its Ray session folder)."""
    import time

    out = tmp_path / "d.parquet"
    proc = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", "generate", "--runs", "400000", "--workers", "2",
                             "--out", str(out), "--ray", "local"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        tree = _descendants(proc.pid)
        if any(name == "ray::_chunk_job" for _, _, name, _ in tree):
            time.sleep(0.5)  # both CPUs at work
            tree = _descendants(proc.pid)
            session = next(s for _, _, _, cmd in tree for s in [_session_of(cmd)] if s)
            return proc, tree, session
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("Ray's tasks never started")


def _stat(pid: int):
    """(start time, state) of a process from /proc, None once it is gone."""
    try:
        data = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return None
    fields = data[data.rindex(b")") + 2:].split()
    return fields[19], fields[0].decode()


def _descendants(pid: int) -> list[tuple[int, bytes, str, str]]:
    """(pid, start time, name, command line) of every descendant of ``pid``."""
    out, stack = [], [pid]
    while stack:
        p = stack.pop()
        for f in Path(f"/proc/{p}/task").glob("*/children"):
            try:
                kids = [int(c) for c in f.read_text().split()]
            except OSError:
                continue
            for c in kids:
                st = _stat(c)
                try:
                    name = Path(f"/proc/{c}/comm").read_text().strip()
                    cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                except OSError:
                    continue
                if st:
                    out.append((c, st[0], cmd.split(" ")[0] if cmd.startswith("ray::") else name, cmd))
                    stack.append(c)
    return out


def _session_of(cmd: str) -> str | None:
    import re

    m = re.search(r"(/[^ =]*/session_[0-9_-]+)", cmd)
    return m.group(1) if m else None


def _alive(tree, session: str) -> list[str]:
    """The processes of ``tree`` still running (same pid, same start time, not a zombie), and any
    process on the machine whose command line names the Ray session."""
    left = [f"{pid} {name}" for pid, start, name, _ in tree if (_stat(pid) or (None, "Z"))[0] == start
            and _stat(pid)[1] not in "ZX"]
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            st = _stat(int(d.name))
            if session in cmd and st and st[1] not in "ZX":
                left.append(f"{d.name} {cmd[:60]}")
    return sorted(set(left))


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_a_ray_local_run_leaves_no_ray_process_however_it_ends(tmp_path, sig):
    """`kill -9` of a `--ray local` run mid-work: within 10 s no process of its Ray session is
    left (Ray's own agents used to linger 30-90 s); SIGTERM: exit 130 in well under 2 s (Ray's
    graceful shutdown took 1.6-2.4 s), one line, and nothing left either."""
    import signal
    import time

    proc, tree, session = _ray_run_with_tasks_running(tmp_path)
    names = {name for _, _, name, _ in tree}
    assert {"raylet", "gcs_server", "ray::_chunk_job"} <= names, names
    t0 = time.monotonic()
    os.kill(proc.pid, getattr(signal, sig))
    rc = proc.wait(30)
    exit_seconds = time.monotonic() - t0
    deadline = t0 + 10
    while _alive(tree, session) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _alive(tree, session) == []
    err = proc.stderr.read().decode()
    if sig == "SIGKILL":
        assert rc == -9
    else:
        assert rc == 130 and exit_seconds < 1.5, (rc, exit_seconds, err)
        assert err.splitlines() == ["gridnav: interrupted"], err
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".")] == []
