"""Every script in examples/ and benchmarks/ answers --help and refuses an unknown argument in
one usage error (exit 2), writing nothing where it was started."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.relative_to(ROOT).as_posix() for folder in ("examples", "benchmarks")
                 for p in (ROOT / folder).glob("*.py"))


def _run(script: str, arg: str, cwd: Path):
    return subprocess.run([sys.executable, str(ROOT / script), arg], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_and_unknown_arguments(script, tmp_path):
    assert len(SCRIPTS) >= 26  # 13 examples, 13 benchmarks: the glob found them
    r = _run(script, "--help", tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("usage: "), (r.returncode, r.stderr[-300:])
    r = _run(script, "--no-such-flag", tmp_path)
    # argparse's usage error: the unknown flag, or a required argument that comes first
    assert r.returncode == 2 and ("unrecognized arguments: --no-such-flag" in r.stderr
                                  or "the following arguments are required" in r.stderr), (r.returncode, r.stderr[-300:])
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []
