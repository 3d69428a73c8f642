"""``@pytest.mark.own_process`` (tests/own_process.py): a native crash fails one test only.

A real pytest session in a subprocess, on a folder whose conftest loads the plugin, with tests
that abort in their teardown (as MAVSDK's ``mavsdk_destroy`` once did), abort only the first
time, fail, pass and are parametrised; then an unmarked test in the same session.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]

CONFTEST = f"""
import os
import sys
sys.path.insert(0, {str(TESTS)!r})
pytest_plugins = ["own_process"]
os.environ.setdefault("SESSION_PID", str(os.getpid()))  # a child keeps its parent's
"""

MARKED = """
import atexit
import os
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.own_process
HERE = Path(__file__).parent


def once(name):
    \"\"\"True the first time only (a flag file per name), counting the runs.\"\"\"
    runs = HERE / f"{name}.runs"
    runs.write_text(runs.read_text() + "x" if runs.exists() else "x")
    return len(runs.read_text()) == 1


@pytest.fixture
def aborts():
    yield 1
    os.abort()


def test_always_aborts(aborts):
    assert aborts == 1


def test_aborts_at_exit_once():
    if once("exit"):
        atexit.register(os.abort)


def test_aborts_in_call_once():
    if once("call"):
        os.abort()


def test_fails():
    assert 1 == 2, "an ordinary failure"


def test_passes():
    assert os.getpid() != int(os.environ["SESSION_PID"])  # it did run in a child


@pytest.mark.timeout(2)
def test_within_its_timeout():
    time.sleep(0.5)  # the child's start is not counted in it


@pytest.mark.parametrize("x", [1, 2])
def test_param(x):
    assert x in (1, 2)
"""

UNMARKED = """
import os


def test_after():
    assert os.getpid() == int(os.environ["SESSION_PID"])  # in the session itself
"""


def test_a_crash_in_a_marked_test_is_its_own_failure_and_the_session_goes_on(
        tmp_path: Path) -> None:
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_marked.py").write_text(MARKED)
    (tmp_path / "test_unmarked.py").write_text(UNMARKED)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-rA", "-p", "no:cacheprovider", "-W",
         "default::pytest.PytestWarning", "test_marked.py", "test_unmarked.py"],
        cwd=tmp_path, capture_output=True, text=True, timeout=240, check=False)
    out = proc.stdout
    assert proc.returncode == 1, out + proc.stderr  # tests failed, the session did not die
    assert "2 failed, 7 passed, 1 warning, 1 error" in out, out
    assert "ERROR test_marked.py::test_always_aborts" in out
    assert "died by SIGABRT during teardown" in out
    assert "Fatal Python error: Aborted" in out  # the child's own output is in the report
    assert "FAILED test_marked.py::test_fails" in out and "an ordinary failure" in out
    # a crash before the call passed is not retried
    assert "FAILED test_marked.py::test_aborts_in_call_once" in out
    assert "died by SIGABRT during call" in out
    assert (tmp_path / "call.runs").read_text() == "x"
    # one that came at the child's exit is, and the crash is said, with the signal
    assert (tmp_path / "exit.runs").read_text() == "xx"
    assert ("test_aborts_at_exit_once: the first child pytest died by SIGABRT (after "
            "teardown); the second run passed") in out
    for passed in ("test_marked.py::test_aborts_at_exit_once", "test_marked.py::test_passes",
                   "test_marked.py::test_within_its_timeout", "test_marked.py::test_param[1]",
                   "test_marked.py::test_param[2]", "test_unmarked.py::test_after"):
        assert f"PASSED {passed}" in out, passed
    assert out.count("test_marked.py::test_aborts_at_exit_once") >= 1
    assert "PASSED test_marked.py::test_always_aborts" in out  # its call, then its teardown
