"""Shared pytest configuration: the test kinds and the fixtures every kind may use.

The folders are the kinds: ``unit/`` (pure functions and services, no sockets, no child
processes), ``integration/`` (real processes over real sockets on 127.0.0.1) and
``interop/`` (real third-party clients: MAVSDK, MAVProxy, a QGroundControl-like client).
Each test is marked with its kind from its folder, so ``pytest -m unit`` is the fast subset.

Fixtures (the plain helpers behind them are in ``support.py``, the stack in
``live_stack.py``): ``free_udp_port``, ``free_tcp_port``, ``run_module`` (``python -m``),
``child_process`` (``subprocess.Popen``, stopped after the test) and ``realtime_stack``
(a session-wide factory of real-time simulator + autopilot pairs, stopped at the end).
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import support

if TYPE_CHECKING:
    from live_stack import LiveStack

pytest_plugins = ["own_process"]  # @pytest.mark.own_process: a test alone in a child pytest

TESTS = Path(__file__).resolve().parent
KINDS = ("unit", "integration", "interop")


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """With ``-m <kind>`` alone, skip importing the other kinds' folders (their marks are
    given by folder, so none of their tests could be selected)."""
    kind = (config.getoption("markexpr", "") or "").strip()
    if kind not in KINDS:
        return None
    try:
        parts = collection_path.resolve().relative_to(TESTS).parts
    except ValueError:
        return None
    if parts and parts[0] in KINDS and parts[0] != kind:
        return True
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test with the kind of the folder it is in."""
    for item in items:
        parts = Path(str(item.fspath)).resolve().relative_to(TESTS).parts
        if parts and parts[0] in KINDS:
            item.add_marker(getattr(pytest.mark, parts[0]))


@pytest.fixture
def free_udp_port() -> int:
    """A UDP port free on 127.0.0.1."""
    return support.free_udp_port()


@pytest.fixture
def free_tcp_port() -> int:
    """A TCP port free on 127.0.0.1."""
    return support.free_tcp_port()


@pytest.fixture
def run_module() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``run_module("gcs", "plot", ..., timeout_s=40, stdin_text=None)``: see support.py."""
    return support.run_module


@pytest.fixture
def child_process() -> Iterator[Callable[..., subprocess.Popen[Any]]]:
    """``child_process(args, **popen_kwargs)``: a Popen that is stopped after the test."""
    started: list[subprocess.Popen[Any]] = []

    def start(args: list[str], **popen_kwargs: Any) -> subprocess.Popen[Any]:
        popen_kwargs.setdefault("stdin", subprocess.DEVNULL)
        proc = subprocess.Popen(args, **popen_kwargs)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        support.stop_process(proc)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


@pytest.fixture(scope="session")
def realtime_stack() -> Iterator[Callable[..., LiveStack]]:
    """``realtime_stack(log_dir=None, **stack_kwargs)``: a started :class:`LiveStack`.

    Real time unless ``lockstep=True``; every stack started is closed at the end of the
    session (or earlier by its ``close()``).  Usable from module-scoped fixtures.
    """
    from live_stack import LiveStack

    started: list[LiveStack] = []

    def start(log_dir: Path | None = None, **stack_kwargs: Any) -> LiveStack:
        stack = LiveStack(log_dir, **stack_kwargs)
        started.append(stack)
        return stack

    yield start
    for stack in reversed(started):
        stack.close()
