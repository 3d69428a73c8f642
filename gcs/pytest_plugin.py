"""pytest plugin of SITL regression tests (entry point ``pytest11``: ``sitl``).

Installed with the package, it is active in any project:

- ``sitl_stack`` (session fixture): a :class:`gcs.flight_stack.SitlSession`, one persistent
  lockstep simulator + autopilot per (model, vehicle overrides), on free ports of
  127.0.0.1, reset over MAVLink between flights, stopped at the end of the session.
- ``sitl_fly`` (function fixture): ``sitl_fly(scenario_or_path, **overrides) -> Flight``
  on that session, its tlog in the test's ``tmp_path``.  When the test fails, the plot
  of each of its flights is written there too, and both paths are printed in the test's
  report (section "sitl flights").
- Scenario files as tests: every ``test_*.scenario.toml`` under the test paths (the ini
  option ``sitl_scenario_files`` sets other name patterns) is one test, which
  passes iff each of its ``[expect]`` keys passes; the failure names each failed key with
  the measured value and the limit, and gives the plot and tlog paths.
- ``--sitl-in-process``: fly in process (:func:`sitl.simulation.simulate`, no MAVLink, no
  tlog); ``--sitl-vehicle FILE``: the base vehicle TOML (default the paper's).

Everything heavy is imported when first used: loading the plugin costs nothing to a
pytest run that does not fly.
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from gcs.flight_stack import Flight, SitlSession

_SESSION = pytest.StashKey["SitlSession"]()
_FLIGHTS = pytest.StashKey[list[tuple["Flight", Path]]]()
"""The flights of a test, each with the folder of its artefacts."""
SECTION = "sitl flights"
SCENARIO_FILES = ("test_*.scenario.toml",)
"""The default name patterns of scenario files collected as tests."""


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--sitl-in-process`` and ``--sitl-vehicle``."""
    group = parser.getgroup("sitl", "SITL regression tests (bounded attitude stack)")
    group.addoption("--sitl-in-process", action="store_true", default=False,
                    help="fly scenarios in process (no simulator or autopilot processes)")
    group.addoption("--sitl-vehicle", metavar="FILE", default=None,
                    help="base vehicle TOML of every flight (default: the paper's)")
    parser.addini("sitl_scenario_files", type="args", default=list(SCENARIO_FILES),
                  help="file name patterns of the scenario files that are tests by "
                  f"themselves (default: {' '.join(SCENARIO_FILES)})")


def _tmp_dir(config: pytest.Config, name: str) -> Path:
    """A new folder under pytest's temporary directory (as ``tmp_path`` makes)."""
    factory = config._tmp_path_factory  # type: ignore[attr-defined]  # set by pytest's tmpdir plugin
    return Path(factory.mktemp(re.sub(r"[\W]", "_", name)[:30], numbered=True))


def session_for(config: pytest.Config) -> SitlSession:
    """The run's one :class:`SitlSession`, started on first use, closed at the end."""
    session = config.stash.get(_SESSION, None)
    if session is None:
        from gcs.flight_stack import SitlSession

        session = SitlSession(workdir=_tmp_dir(config, "sitl-session"),
                              vehicle_file=config.getoption("sitl_vehicle"),
                              in_process=config.getoption("sitl_in_process"))
        config.stash[_SESSION] = session
        config.add_cleanup(session.close)
    return session


@pytest.fixture(scope="session")
def sitl_stack(pytestconfig: pytest.Config) -> SitlSession:
    """The persistent SITL session (:class:`gcs.flight_stack.SitlSession`)."""
    return session_for(pytestconfig)


@pytest.fixture
def sitl_fly(sitl_stack: SitlSession, request: pytest.FixtureRequest,
             tmp_path: Path) -> Callable[..., Flight]:
    """``sitl_fly(scenario_or_path, **overrides) -> Flight``; artefacts in ``tmp_path``."""
    flights = request.node.stash.setdefault(_FLIGHTS, [])

    def fly(scenario_or_path: Any, **overrides: Any) -> Flight:
        spec = sitl_stack.resolve(scenario_or_path, **overrides)
        stem = f"{len(flights) + 1:02d}-{re.sub(r'[^A-Za-z0-9_.-]+', '_', spec.scenario.name)}"
        tlog = None if sitl_stack.stack.in_process else tmp_path / f"{stem}.tlog"
        flight = sitl_stack.fly(spec, tlog_path=tlog)
        flights.append((flight, tmp_path / f"{stem}.png"))
        return flight

    return fly


def _artefacts(flights: list[tuple[Flight, Path]]) -> str:
    """Each flight's verdicts and its plot (written now) and tlog paths."""
    lines = []
    for flight, plot in flights:
        if flight.plot_path is None:
            flight.plot(plot)
        lines.append(flight.report())
    return "\n".join(lines)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """On a failed test that flew, plot its flights and print their artefacts' paths."""
    outcome = yield
    report = outcome.get_result()
    flights = item.stash.get(_FLIGHTS, None)
    if not flights or report.when != "call" or not report.failed \
            or isinstance(item, ScenarioItem):
        return
    report.sections.append((SECTION, _artefacts(flights)))
    for flight, _ in flights:
        item.user_properties.append(("sitl_plot", str(flight.plot_path)))
        if flight.tlog_path is not None:
            item.user_properties.append(("sitl_tlog", str(flight.tlog_path)))


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    """Scenario files named as ``sitl_scenario_files`` says are tests.

    The default, ``test_*.scenario.toml``, is a name no other tool's file has: the plugin is
    active in every project of an environment with the package, whose other ``.toml`` files
    (settings, fixtures) are not scenarios.
    """
    if file_path.suffix != ".toml":
        return None
    patterns = parent.config.getini("sitl_scenario_files")
    if any(fnmatch.fnmatch(file_path.name, pattern) for pattern in patterns):
        return ScenarioFileNode.from_parent(parent, path=file_path)
    return None


class ScenarioFileNode(pytest.File):
    """A scenario file: one test."""

    def collect(self) -> Iterator[pytest.Item]:
        """The one :class:`ScenarioItem` of the file."""
        name = self.path.name.removesuffix(".toml").removesuffix(".scenario")
        yield ScenarioItem.from_parent(self, name=name)


class ExpectationFailed(Exception):
    """A scenario file's expectation failed (the item's failure text says which)."""


class ScenarioItem(pytest.Item):
    """Fly the scenario file; pass iff every ``[expect]`` key passes."""

    def runtest(self) -> None:
        """Fly on the session's stack; raise :class:`ExpectationFailed` on a failed key."""
        from sitl.scenario_files import ScenarioFileError

        session = session_for(self.config)
        directory = _tmp_dir(self.config, self.path.stem)
        tlog = None if session.stack.in_process else directory / f"{self.path.stem}.tlog"
        try:
            flight = session.fly(self.path, tlog_path=tlog)
        except ScenarioFileError as exc:
            raise ExpectationFailed(str(exc)) from None
        for key, value in (("scenario", flight.name), ("passed", flight.passed)):
            self.user_properties.append((f"sitl_{key}", value))
        if not flight.passed:
            _artefacts([(flight, directory / f"{self.path.stem}.png")])
            self.user_properties.append(("sitl_plot", str(flight.plot_path)))
            raise ExpectationFailed(flight.report())

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> str | Any:
        """The failed keys with measured values and limits, and the artefacts' paths."""
        if isinstance(excinfo.value, ExpectationFailed):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        """Where the test is: the scenario file."""
        return self.path, None, f"scenario file {self.path.name}"
