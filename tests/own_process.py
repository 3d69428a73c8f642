"""``@pytest.mark.own_process``: a test that runs alone in a child ``python -m pytest``.

For the tests that load a third-party native library into the test process (MAVSDK 4's C++
core, ``mavsdk.asyncio``).  Once, ``mavsdk_destroy`` aborted (SIGABRT) in a fixture's teardown
and took the whole CI session with it, with no report of the tests left.  A marked test runs
with its fixtures in a fresh interpreter (``python -m pytest NODEID``); its setup, call and
teardown reports come back to this session (pytest's own report serialisation, as
pytest-xdist does), so it is reported as any other test.  ``-k``, ``-m``, ``-x`` act in this
session; the child gets the node id and the project's own configuration, not this session's
other options (``-s``, ``-W``, ``--timeout``).  A marked module's module-scoped fixtures are
set up once per test (each test is its own session).  pytest-timeout's timer runs in the
child (this session sets none for a marked test); the child's run is bounded as a backstop.

A child killed by a signal (a native crash) fails only its test: the phase it died in (or its
teardown, when it died at its exit) gets a failed report with the signal and the child's last
output.  A child that died after the test's call had passed (in a teardown or at its exit: the
``mavsdk_destroy`` case) is run once more; when that run passes, the test passes with a warning
that names the signal and keeps the first run's output (with warnings as errors, it fails).  A
test that fails in the ordinary way, a crash before the call passed, and a second crash are
never retried.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest
from _pytest.reports import TestReport
from _pytest.runner import CallInfo

MARK = "own_process"
ENV = "BA_OWN_PROCESS_REPORTS"
"""Set in a child: the file its reports go to, one JSON line each (and no child of its own)."""
OUTPUT_TAIL_CHARS = 6000
"""How much of a dead child's output goes into the report."""
PHASES = ("setup", "call", "teardown")
START_MARGIN_S = 120.0
"""Beyond its test's timeout, what a child may take to start, collect and end."""
STOP_GRACE_S = 10.0
"""After an interrupt, how long a child has to tear its fixtures down (after SIGINT)."""

_config: pytest.Config | None = None
_reports_path: str | None = None
"""In a child: the file its reports go to (taken out of the environment, so that a pytest the
test runs itself does not write there too)."""


@dataclass
class ChildRun:
    """What one child pytest gave: its reports, how it ended and what it printed."""

    reports: list[TestReport]
    returncode: int
    output: str

    @property
    def signal_name(self) -> str | None:
        """The signal that killed the child (``SIGABRT``), or None when it exited."""
        if self.returncode >= 0:
            return None
        try:
            return signal.Signals(-self.returncode).name
        except ValueError:
            return f"signal {-self.returncode}"


def pytest_configure(config: pytest.Config) -> None:
    """Register the mark; in a child, keep the config and the reports' file."""
    global _config, _reports_path
    _reports_path = _reports_path or os.environ.pop(ENV, None)
    config.addinivalue_line("markers", f"{MARK}: run this test alone in a child pytest "
                                       "(tests/own_process.py)")
    _config = config


def _in_parent(item: pytest.Item) -> bool:
    """True for a marked test in the session that hands it to a child."""
    return _reports_path is None and item.get_closest_marker(MARK) is not None


@pytest.hookimpl(optionalhook=True)
def pytest_timeout_set_timer(item: pytest.Item, settings: object) -> bool | None:
    """No pytest-timeout timer here around a marked test: its child times it."""
    return True if _in_parent(item) else None


@pytest.hookimpl(optionalhook=True)
def pytest_timeout_cancel_timer(item: pytest.Item) -> bool | None:
    """Nothing to cancel for a marked test (no timer was set)."""
    return True if _in_parent(item) else None


def pytest_runtest_logreport(report: TestReport) -> None:
    """In a child: append each report of the test to the parent's file."""
    path = _reports_path
    if not path or _config is None:
        return
    data = _config.hook.pytest_report_to_serializable(config=_config, report=report)
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(data) + "\n")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
    """Run a marked test in a child and log the child's reports as this session's."""
    if not _in_parent(item):
        return None
    ihook = item.ihook
    ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    reports = reports_of(item)
    # What the previous test left set up and this one's successor does not need, torn down
    # as runtestprotocol's teardown would (nothing of this test was set up here); a failing
    # finalizer is this test's teardown error, as there.
    call = CallInfo.from_call(lambda: item.session._setupstate.teardown_exact(nextitem),
                              when="teardown")
    if call.excinfo is not None:
        reports = [r for r in reports if r.when != "teardown"]
        reports.append(ihook.pytest_runtest_makereport(item=item, call=call))
    for report in reports:
        ihook.pytest_runtest_logreport(report=report)
    ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True


def reports_of(item: pytest.Item) -> list[TestReport]:
    """The reports of ``item`` run in a child, run again once if the first child crashed."""
    first = run_child(item)
    called = any(r.when == "call" and r.passed for r in first.reports)
    if first.signal_name is None or not called:
        return complete(item, first)
    second = run_child(item)
    if second.signal_name is not None or second.returncode != 0:
        return complete(item, first)  # the first run's crash is the one to read
    try:
        warnings.warn(pytest.PytestWarning(
            f"{item.nodeid}: the first child pytest died by {first.signal_name} "
            f"(after {phase_reached(first)}); the second run passed. First run's output:\n"
            + first.output[-OUTPUT_TAIL_CHARS:]), stacklevel=1)
    except Warning:  # warnings are errors (-W error): the crash fails the test
        return complete(item, first)
    return complete(item, second)


def timeout_of(item: pytest.Item) -> float:
    """The test's pytest-timeout (s): its mark, else the ini's, else 300."""
    marker = item.get_closest_marker("timeout")
    if marker is not None and (marker.args or "timeout" in marker.kwargs):
        return float(marker.args[0] if marker.args else marker.kwargs["timeout"])
    try:
        return float(item.config.getini("timeout") or 300.0)
    except (ValueError, TypeError):
        return 300.0


def run_child(item: pytest.Item) -> ChildRun:
    """``python -m pytest NODEID`` in the session's root folder; its reports read back."""
    config = item.config
    limit_s = timeout_of(item) + START_MARGIN_S
    with tempfile.TemporaryDirectory(prefix="own-process-") as tmp:
        out = Path(tmp) / "reports.jsonl"
        out.touch()
        cmd = [sys.executable, "-m", "pytest", item.nodeid, "-q", "-p", "no:cacheprovider",
               "--no-header"]
        with subprocess.Popen(cmd, cwd=config.rootpath, env={**os.environ, ENV: str(out)},
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, errors="replace") as proc:
            try:
                output, _ = proc.communicate(timeout=limit_s)
                returncode = proc.returncode
            except subprocess.TimeoutExpired:
                proc.kill()
                output, _ = proc.communicate()
                returncode, output = 1, f"{output}\n[no end within {limit_s:g} s: killed]"
            except BaseException:  # an interrupt: the child tears down its fixtures first
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                raise
        lines = out.read_text(encoding="utf-8").splitlines()
    reports = [config.hook.pytest_report_from_serializable(config=config, data=json.loads(x))
               for x in lines]
    return ChildRun([r for r in reports if isinstance(r, TestReport) and r.nodeid == item.nodeid],
                    returncode, output)


def phase_reached(run: ChildRun) -> str:
    """``"setup"``, ``"call"`` or ``"teardown"``: the last phase the child reported, or
    ``"nothing"``."""
    return run.reports[-1].when if run.reports else "nothing"


def complete(item: pytest.Item, run: ChildRun) -> list[TestReport]:
    """The child's reports, with a failed report for the phase it never reported (or for
    its teardown, when it died after reporting every phase)."""
    reports = list(run.reports)
    done = [r.when for r in reports]
    if done[-1:] == ["teardown"] and run.returncode in (0, 1):
        return reports  # ran to its end: passed (0) or failed in the ordinary way (1)
    how = f"died by {run.signal_name}" if run.signal_name else f"exited with {run.returncode}"
    missing = next((p for p in PHASES if p not in done), None)
    if missing is None:  # every phase reported, then the child died at its exit
        reports = [r for r in reports if r.when != "teardown"]
        missing, when = "teardown", "after its teardown (at its exit)"
    else:
        when = f"during {missing}" if done else "before any report"
    text = (f"the child pytest running this test {how} {when} (tests/own_process.py); "
            f"its last output:\n{run.output[-OUTPUT_TAIL_CHARS:]}")
    reports.append(TestReport(item.nodeid, item.location, dict.fromkeys(item.keywords, 1),
                              "failed", text, missing, sections=[], duration=0.0))
    return reports
