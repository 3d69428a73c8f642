"""Shared pytest configuration: the test kinds and the helpers every kind may use.

The folders are the kinds: ``unit/`` (pure functions and services, no sockets, no child
processes), ``integration/`` (real processes over real sockets on 127.0.0.1) and
``interop/`` (real third-party clients: MAVSDK, MAVProxy, a QGroundControl-like client).
Each test is marked with its kind from its folder, so ``pytest -m unit`` is the fast subset.
"""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
KINDS = ("unit", "integration", "interop")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test with the kind of the folder it is in."""
    for item in items:
        parts = Path(str(item.fspath)).resolve().relative_to(TESTS).parts
        if parts and parts[0] in KINDS:
            item.add_marker(getattr(pytest.mark, parts[0]))
