"""Fixtures of the integration tests that launch a command and watch its children."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Iterator

import pytest
from test_process_signals import alive


@pytest.fixture
def launched() -> Iterator[list[tuple[subprocess.Popen[bytes], dict[int, str]]]]:
    """Whatever the test launched, and the children it saw; all killed at the end."""
    started: list[tuple[subprocess.Popen[bytes], dict[int, str]]] = []
    yield started
    for proc, kids in started:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for pid in alive(kids):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
