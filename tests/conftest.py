"""Shared fixtures."""

import signal

import pytest

# The tests are an application of the library: like the CLI, they import the backend packages,
# so that "physics" is registered in gridnav.backend whatever test runs first (a test that needs
# a fresh registry runs in a subprocess: tests/test_backend.py).
import physics  # noqa: F401,E402


@pytest.fixture(autouse=True)
def _keep_sigterm_handler():
    """`gridnav.app.cli.main` installs a SIGTERM handler; restore the runner's after each test."""
    old = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, old)
