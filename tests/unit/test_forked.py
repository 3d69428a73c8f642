"""When fork start is used (``sitl/forked.py``): its switches, without forking anything."""

from __future__ import annotations

import asyncio

import pytest

from sitl import forked


def test_ba_fork_start_0_turns_it_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(forked.ENV, "0")
    assert forked.enabled() is False and forked.can_fork() is False
    monkeypatch.setenv(forked.ENV, "1")
    assert forked.enabled() is True


def test_no_fork_inside_a_running_event_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(forked.ENV, "1")

    async def inside() -> bool:
        return forked.can_fork()

    assert asyncio.run(inside()) is False


def test_only_python_dash_m_is_forked() -> None:
    with pytest.raises(ValueError, match="python -m PACKAGE"):
        forked.fork_child(["script.py", "serve"])


def test_an_exit_code_as_the_interpreter_gives_it(capsys: pytest.CaptureFixture[str]) -> None:
    assert forked._exit_code(None) == 0
    assert forked._exit_code(2) == 2
    assert forked._exit_code(256 + 3) == 3
    assert forked._exit_code("sitl: bad") == 1
    assert capsys.readouterr().err == "sitl: bad\n"
