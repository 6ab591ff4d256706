"""Shared fixtures."""

import signal

import pytest


@pytest.fixture(autouse=True)
def _keep_sigterm_handler():
    """`gridnav.cli.main` installs a SIGTERM handler; restore the runner's after each test."""
    old = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, old)
