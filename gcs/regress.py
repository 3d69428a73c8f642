"""``gcs regress PATH... --jobs N --junit FILE --report DIR [--in-process]``.

PATHs are scenario files or folders (their ``*.toml``, sorted).  Every file is checked
first (a bad one: ``FILE: KEY: RULE``, exit code 2, nothing flown).  Then ``--jobs``
worker processes (default: the cores) fly them, each on ONE persistent lockstep stack
(:class:`gcs.flight_stack.SitlSession`: reset and set up over MAVLink between flights,
never restarted; a second stack only for another model or ``[vehicle]`` key).  Files go
to the workers sorted by that key, so a worker seldom needs a second stack.  Each flight
depends only on its file (its seed, its initial state, its gains), so the verdicts and
figures are the same whatever ``--jobs`` is.

Output: one line per file (in file order) and a total; a live progress line on a
terminal; ``--junit``: JUnit XML; ``--report``: one PNG and one tlog per flight, an index
(Markdown and HTML) and ``results.json`` (:mod:`gcs.regress_report`).  Exit code 0 when
every expectation passed, 1 when one failed or a flight could not be flown, 2 for a usage
error or a bad file.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, TextIO

from gcs.progress import Progress
from gcs.regress_report import FlightResult, write_junit, write_report
from gcs.shell import ToolError
from mavlink_dialect.cliargs import UsageError

_session: Any = None
_options: dict[str, Any] = {}


def scenario_files(paths: Sequence[str]) -> list[Path]:
    """The files named, and the ``*.toml`` of the folders named (sorted), in order given."""
    out: list[Path] = []
    for text in paths:
        path = Path(text)
        if path.is_dir():
            found = sorted(p for p in path.glob("*.toml") if p.is_file())
            if not found:
                raise UsageError(f"{path}: no scenario files (*.toml) in this folder")
            out += found
        elif path.is_file():
            out.append(path)
        else:
            raise UsageError(f"{path}: no such scenario file or folder")
    return out


def unique_stems(files: Sequence[Path]) -> list[str]:
    """One name per file for its artefacts: the stem, ``-2``, ``-3`` ... on a clash."""
    seen: dict[str, int] = {}
    out = []
    for f in files:
        n = seen.get(f.stem, 0) + 1
        seen[f.stem] = n
        out.append(f.stem if n == 1 else f"{f.stem}-{n}")
    return out


class _NotATerminal:
    """A worker's stderr: what it writes goes through, but no live progress line of fly."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        return self._stream.write(text)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:
        return False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)  # encoding, fileno, ... of the real stream


def _init_worker(options: dict[str, Any]) -> None:
    """Worker start: its session is made on the first flight, closed when the worker ends."""
    _options.update(options)
    sys.stderr = _NotATerminal(sys.stderr)  # type: ignore[assignment]


def _worker_session() -> Any:
    global _session
    if _session is None:
        from multiprocessing.util import Finalize

        from gcs.flight_stack import SitlSession

        _session = SitlSession(vehicle_file=_options.get("vehicle_file"),
                               in_process=_options.get("in_process", False))
        Finalize(None, _session.close, exitpriority=10)
    return _session


def fly_file(index: int, file: str, stem: str) -> FlightResult:
    """Fly one file in this worker (its persistent session); never raises for a flight."""
    from gcs.client import LinkTimeout
    from gcs.fly import FlightError
    from sitl.processes import ChildError
    from sitl.scenario_files import ScenarioFileError

    report = _options.get("report")
    result = FlightResult(index=index, file=file, stem=stem)
    wall0 = time.perf_counter()
    try:
        session = _worker_session()
        tlog = None
        if report is not None and not _options.get("in_process"):
            tlog = Path(report) / "tlogs" / f"{stem}.tlog"
        flight = session.fly(file, tlog_path=tlog)
        if report is not None:
            flight.plot(Path(report) / f"{stem}.png")
    except (FlightError, ChildError, LinkTimeout, ScenarioFileError, OSError) as exc:
        result.error = f"{type(exc).__name__}: {exc}"
        result.wall_s = time.perf_counter() - wall0
        return result
    result.name = flight.name
    result.passed = flight.passed
    result.verdicts = list(flight.summary["expectations"])
    result.summary = flight.summary
    result.plot = None if flight.plot_path is None else str(flight.plot_path)
    result.tlog = None if tlog is None else str(tlog)
    result.stack_pid = flight.stack_pid
    result.wall_s = time.perf_counter() - wall0
    return result


async def regress(files: Sequence[Path], *, jobs: int, report: Path | None,
                  vehicle_file: str | None, in_process: bool,
                  progress: Progress | None = None) -> list[FlightResult]:
    """Fly ``files`` on ``jobs`` worker processes; the results in file order."""
    from gcs.flight_stack import stack_key
    from sitl.scenario_files import ScenarioFileError, load_scenario_file

    specs = [load_scenario_file(f) for f in files]  # every file checked before flying
    for spec in specs:
        spec.vehicle(vehicle_file)  # its [vehicle] overrides and disturbances, too
        if not in_process and (spec.law or "bounded") != "bounded":
            raise ScenarioFileError(f"{spec.path}: law: the autopilot flies the bounded law "
                                    f"(26)/(28) only; {spec.law!r} needs --in-process")
    stems = unique_stems(files)
    order = sorted(range(len(files)), key=lambda i: (stack_key(specs[i]), i))
    options = {"report": None if report is None else str(report),
               "vehicle_file": vehicle_file, "in_process": in_process}
    executor = ProcessPoolExecutor(max_workers=max(1, min(jobs, len(files))),
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(options,))
    results: dict[int, FlightResult] = {}
    t0 = time.monotonic()
    try:
        pending = [asyncio.wrap_future(executor.submit(fly_file, i, str(files[i]), stems[i]))
                   for i in order]
        for next_done in asyncio.as_completed(pending):
            try:
                got = await next_done
            except BrokenProcessPool:  # killed (out of memory, a signal): its flight is lost
                raise ToolError("a worker process died while flying (out of memory or "
                                f"killed): {len(results)} of {len(files)} files flown") from None
            results[got.index] = got
            if progress is not None:
                failed = sum(r.passed is not True for r in results.values())
                progress.update(f"regress: {len(results)} of {len(files)} flown, {failed} "
                                f"failed, {jobs} jobs, {time.monotonic() - t0:.1f} s",
                                force=True)
        executor.shutdown(wait=True)  # each worker closes its session (Finalize) and exits
    finally:
        if progress is not None:
            progress.done()
        # A cancel (SIGTERM, Ctrl-C) or a dead worker: stop the others now; their stacks'
        # children get SIGTERM with them (PR_SET_PDEATHSIG).
        workers = list((executor._processes or {}).values())
        executor.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            if worker.is_alive():
                worker.terminate()
        for worker in workers:
            worker.join(10.0)
    return [results[i] for i in range(len(files))]


def jobs_arg(text: str) -> int:
    """Argparse type: a number of worker processes, 1..256."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 1 <= value <= 256:
        raise argparse.ArgumentTypeError(f"must be in 1..256, got {value}")
    return value


def add_parser(sub: Any) -> None:
    """``gcs regress`` and its options."""
    from sitl.processes import stop_on_signals

    p = sub.add_parser("regress", help="fly a folder of scenario files, JUnit XML and a report")
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="scenario files (.toml) or folders of them (their *.toml, sorted)")
    p.add_argument("--jobs", type=jobs_arg, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes, each with one persistent stack (default: the "
                   f"cores, {os.cpu_count() or 1} here)")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML here (for CI)")
    p.add_argument("--report", metavar="DIR",
                   help="write one PNG and one tlog per flight, index.md, index.html and "
                   "results.json here")
    p.add_argument("--in-process", action="store_true",
                   help="fly in process (sitl simulate's loop) instead of over MAVLink")
    p.add_argument("--vehicle", metavar="FILE",
                   help="base vehicle TOML under each file's [vehicle] (default: the paper's)")
    p.set_defaults(func=lambda args: stop_on_signals(cmd_regress(args)))


async def cmd_regress(args: argparse.Namespace) -> int:
    """Run the files; print one line each and the total; write the JUnit XML and report."""
    files = scenario_files(args.paths)
    report = Path(args.report) if args.report else None
    t0 = time.monotonic()
    results = await regress(files, jobs=args.jobs, report=report, vehicle_file=args.vehicle,
                            in_process=args.in_process, progress=Progress(period_s=0.5))
    total_s = time.monotonic() - t0
    for r in results:
        print(r.line())
    passed = sum(r.passed is True for r in results)
    failed = sum(r.passed is False for r in results)
    errors = sum(r.passed is None for r in results)
    print(f"{len(results)} scenario files: {passed} passed, {failed} failed, {errors} not "
          f"flown in {total_s:.1f} s ({args.jobs} jobs, "
          f"{'in process' if args.in_process else 'MAVLink lockstep'})")
    if args.junit:
        print(f"wrote {write_junit(args.junit, results, total_s)}")
    if report is not None:
        print(f"wrote {write_report(report, results) / 'index.html'}")
    return 0 if passed == len(results) else 1
