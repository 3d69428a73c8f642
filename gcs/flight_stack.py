"""Fly scenario files on persistent lockstep stacks: the Python API of SITL regression tests.

:class:`FlightStack` (asyncio) keeps one simulator + autopilot pair in lockstep per
(model, vehicle overrides) key, started on first use on free ports of 127.0.0.1, and
flies each scenario on it after a setup and a reset over MAVLink (``MAV_CMD_BA_SIM_SETUP``
then ``MAV_CMD_BA_SIM_RESET``: seed, noise, test stand, gyro range, initial state), with
the file's gains set by PARAM_SET when they differ from what the vehicle flies.  Each
flight gives a :class:`Flight`: the summary of ``sitl simulate``, the time series as
numpy arrays, the verdicts of the file's ``[expect]``, the tlog of what the ground station
received (as ``gcs fly --connect --tlog``) and, on demand, the plot.  ``in_process=True``
flies :func:`sitl.simulation.simulate` instead (no MAVLink, no tlog).

:class:`SitlSession` is the same for synchronous code (a pytest session, a script): the
stack's event loop runs in a background thread, as :class:`sitl.stack.StackThread`.
The children die with that thread (``PR_SET_PDEATHSIG``); :meth:`FlightStack.close` stops
them first.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Coroutine, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from airframe.toml_text import TomlWriteError, toml_document
from airframe.vehicle import Vehicle
from autopilot import quaternion as quat
from autopilot.law import Gains, make_law
from gcs.client import GcsClient
from gcs.flight_overrides import OverrideError, override_named, with_overrides
from sitl.metrics import geodesic_error_deg, summarize
from sitl.processes import START_TIMEOUT_S
from sitl.scenario_files import ScenarioFile, ScenarioFileError, resolve_scenario, scenario_gains
from sitl.simulation import Model, Trajectory
from sitl.stack import Stack

T = TypeVar("T")
#: Summary keys that depend on the wall clock (left out when runs are compared).
WALL_CLOCK_KEYS = ("wall_time_s", "real_time_factor")


@dataclass
class Flight:
    """One flown scenario: what it did and whether it met its expectations."""

    name: str
    summary: dict[str, Any]
    series: dict[str, np.ndarray]
    """``t_s`` (N,), ``q``/``q_ref`` (N, 4), ``euler_deg``/``euler_ref_deg`` (N, 3, ZYX),
    ``error_deg`` (N,, angle of the error quaternion), ``omega_rad_s``, ``gamma_nm``,
    ``demand_nm``, ``disturbance_nm`` (N, 3), ``motor_commands`` (N, 4), ``height_m`` (N,)."""
    verdicts: tuple[Any, ...]
    """:class:`sitl.expectations.Verdict` of each ``[expect]`` key, in the file's order."""
    passed: bool
    tlog_path: Path | None
    plot_path: Path | None
    trajectory: Trajectory
    source: Path | None = None
    """The scenario file flown (the shipped file for a built-in name)."""
    stack_pid: int | None = None
    """The process id of the simulator that flew it (None in process): one per stack."""

    @property
    def failures(self) -> list[str]:
        """The text of each failed expectation (``key: measured vs limit``)."""
        return [v.text for v in self.verdicts if not v.passed]

    def plot(self, path: str | Path | None = None) -> Path:
        """Write the paper-style figure (angles, rates, torques, motors); returns its path.

        Default path: next to the tlog, else ``NAME.png`` in the current directory.
        """
        if path is None:
            path = self.plot_path or (self.tlog_path.with_suffix(".png") if self.tlog_path
                                      else Path(f"{self.name}.png"))
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        import matplotlib.pyplot as plt

        from sitl.figures import plot_trajectory

        plt.close(plot_trajectory(self.trajectory, path))
        self.plot_path = path
        return path

    def report(self) -> str:
        """Several lines: one per verdict, then the artefacts' paths."""
        lines = [f"{self.name}: {'passed' if self.passed else 'FAILED'}"]
        lines += [f"  {v.text}" for v in self.verdicts]
        if not self.verdicts:
            lines.append("  (no [expect] in the scenario)")
        for what, path in (("plot", self.plot_path), ("tlog", self.tlog_path)):
            if path is not None:
                lines.append(f"  {what}: {path}")
        return "\n".join(lines)


def flight_series(traj: Trajectory) -> dict[str, np.ndarray]:
    """The time series of a trajectory as plain arrays (see :attr:`Flight.series`)."""
    return {
        "t_s": traj.t_s, "q": traj.q, "q_ref": traj.q_ref,
        "euler_deg": np.degrees(quat.to_euler_zyx(traj.q)),
        "euler_ref_deg": np.degrees(quat.to_euler_zyx(traj.q_ref)),
        "error_deg": geodesic_error_deg(traj.q, traj.q_ref),
        "omega_rad_s": traj.omega_rad_s, "gamma_nm": traj.gamma_nm,
        "demand_nm": traj.demand_nm, "disturbance_nm": traj.disturbance_nm,
        "motor_commands": traj.motor_commands, "height_m": -traj.position_m[:, 2],
    }


def stack_key(spec: ScenarioFile) -> tuple[str, str]:
    """What needs a stack of its own: the model and the vehicle overrides."""
    return (spec.model or Model.QUADROTOR.value,
            json.dumps(spec.vehicle_overrides, sort_keys=True))


class _FlightClient(GcsClient):
    """A ground-station client whose subscriptions of one flight are undone after it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._undo: list[Callable[[], None]] = []

    def subscribe(self, kinds: str | Iterable[str],
                  fn: Callable[[Any], None]) -> Callable[[], None]:
        """As :meth:`GcsClient.subscribe`, remembered for :meth:`end_flight`."""
        undo = super().subscribe(kinds, fn)
        self._undo.append(undo)
        return undo

    def end_flight(self) -> None:
        """Undo every subscription made since the last call."""
        undo, self._undo = self._undo, []
        for fn in undo:
            fn()


@dataclass
class _Running:
    """One started stack and what it flies now."""

    stack: Stack
    client: _FlightClient
    vehicle: Vehicle
    gains: Gains
    offboard_timeout_set: bool = False
    flights: int = 0

    @property
    def alive(self) -> bool:
        """Both children still run."""
        return all(c is not None and c.process.returncode is None
                   for c in (self.stack.sim, self.stack.autopilot))


@dataclass
class FlightStack:
    """Persistent lockstep stacks, one per (model, vehicle overrides), and their flights.

    ``workdir``: where tlogs, plots and the files of overridden scenarios go (default: a
    temporary folder removed by :meth:`close`).  ``vehicle_file``: the base vehicle TOML
    (default the paper's).  ``max_stacks``: running stacks kept at once (the least
    recently used is stopped for a new key).
    """

    workdir: Path | None = None
    vehicle_file: str | Path | None = None
    in_process: bool = False
    max_stacks: int = 2
    _running: dict[tuple[str, str], _Running] = field(default_factory=dict)
    _own_workdir: bool = False
    _count: int = 0

    def __post_init__(self) -> None:
        if self.workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix="sitl-flights-"))
            self._own_workdir = True
        self.workdir = Path(self.workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)

    @property
    def started_stacks(self) -> int:
        """How many stacks run now."""
        return len(self._running)

    def resolve(self, scenario_or_path: str | Path | ScenarioFile,
                **overrides: Any) -> ScenarioFile:
        """The scenario file to fly: a built-in name, a path or a parsed file, overridden.

        Raises :class:`~sitl.scenario_files.ScenarioFileError` (``FILE: KEY: RULE``) for a
        bad file or a bad override, naming the override.
        """
        spec = scenario_or_path if isinstance(scenario_or_path, ScenarioFile) \
            else resolve_scenario(str(scenario_or_path))
        if not overrides:
            return spec
        try:
            data = with_overrides(spec.path, overrides)
            text = toml_document(data)
        except (OverrideError, TomlWriteError) as exc:
            raise ScenarioFileError(str(exc)) from None
        assert self.workdir is not None
        self._count += 1
        file = self.workdir / "scenarios" / f"{self._count:04d}-{spec.path.name}"
        file.parent.mkdir(parents=True, exist_ok=True)
        file.write_text(text, encoding="utf-8")
        try:
            return resolve_scenario(str(file))
        except ScenarioFileError as exc:
            message = str(exc).replace(f"{file}: ", "", 1)
            which = override_named(f"{file}: {message}", overrides)
            head = f"{spec.path}: override {which}" if which else f"{spec.path} (overridden)"
            if which and message.startswith(f"{which}: "):
                message = message[len(which) + 2:]
            raise ScenarioFileError(f"{head}: {message}") from None

    async def fly(self, scenario_or_path: str | Path | ScenarioFile, *,
                  tlog_path: str | Path | None = None, plot_path: str | Path | None = None,
                  **overrides: Any) -> Flight:
        """Fly one scenario (overrides: see :mod:`gcs.flight_overrides`); returns the flight.

        ``tlog_path``: where the flight's tlog goes (default ``workdir/NAME-K.tlog``);
        ``plot_path``: write the figure there too (default: only on :meth:`Flight.plot`).
        """
        from sitl.expectations import judge, passed

        spec = self.resolve(scenario_or_path, **overrides)
        name = spec.scenario.name
        pid = None
        if self.in_process:
            traj = self._simulate(spec)
            tlog = None
        else:
            assert self.workdir is not None
            self._count += 1
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
            tlog = Path(tlog_path) if tlog_path is not None \
                else self.workdir / f"{safe}-{self._count:04d}.tlog"
            traj, pid = await self._fly_mavlink(spec, tlog)
        verdicts = tuple(judge(traj, spec.expect))
        ok = passed(verdicts)
        summary = summarize(traj)
        summary["transport"] = "in-process" if self.in_process else "mavlink"
        summary["lockstep"] = True
        summary["expectations"] = [dataclasses.asdict(v) for v in verdicts]
        summary["passed"] = ok
        flight = Flight(name=name, summary=summary, series=flight_series(traj),
                        verdicts=verdicts, passed=ok, tlog_path=tlog, plot_path=None,
                        trajectory=traj, source=spec.path, stack_pid=pid)
        if plot_path is not None:
            flight.plot(plot_path)
        return flight

    def _simulate(self, spec: ScenarioFile) -> Trajectory:
        from sitl.simulation import simulate

        law_name = spec.law or "bounded"
        law = make_law("unbounded" if law_name == "unbounded" else "bounded",
                       scenario_gains(spec.gains),
                       sign_selection=law_name != "no-sign-selection")
        return simulate(spec.scenario, law, spec.vehicle(self.vehicle_file),
                        model=Model(spec.model or Model.QUADROTOR.value),
                        seed=spec.seed or 0, noise=True if spec.noise is None else spec.noise)

    async def _fly_mavlink(self, spec: ScenarioFile, tlog: Path) -> tuple[Trajectory, int]:
        """The flight on the stack of ``spec``'s key, and that stack's simulator pid."""
        from gcs.flight_setup import VehicleRefused, reset_vehicle
        from gcs.fly import LOCKSTEP_OFFBOARD_TIMEOUT_S, FlightError, fly, set_vehicle_gains
        from mavlink_dialect.tlog import TlogWriter

        if (spec.law or "bounded") != "bounded":
            raise ScenarioFileError(f"{spec.path}: law: the autopilot flies the bounded law "
                                    f"(26)/(28) only; {spec.law!r} flies in process only")
        key = stack_key(spec)
        running = await self._stack_for(spec)
        gains = scenario_gains(spec.gains)
        client = running.client
        recorder = TlogWriter(tlog)
        undo = client.subscribe("*", lambda m: recorder.write(time.time_ns() // 1000,
                                                              m.get_msgbuf()))
        try:
            if gains != running.gains:
                await set_vehicle_gains(client, gains)
                running.gains = gains
            timeout = None if running.offboard_timeout_set else LOCKSTEP_OFFBOARD_TIMEOUT_S
            traj = await fly(client, spec.scenario, running.vehicle, gains,
                             seed=spec.seed or 0,
                             noise=True if spec.noise is None else spec.noise,
                             lockstep=True, offboard_timeout_s=timeout, setup=True)
            # Held at the start again: an idle stack's simulator then slows to real time
            # (sitl.server.IDLE_HELD_AFTER_S) instead of flying on at full speed.
            with contextlib.suppress(FlightError):  # the next flight resets it anyway
                await reset_vehicle(client, spec.scenario)
            running.offboard_timeout_set = True
            running.flights += 1
        except VehicleRefused:  # the vehicle said no to a setting: it is as it was
            raise
        except Exception as exc:  # a stack in an unknown state is not flown again
            dead = [c for c in (running.stack.sim, running.stack.autopilot)
                    if c is not None and c.process.returncode is not None]
            self._running.pop(key, None)
            await self._stop(running)
            if dead:
                raise FlightError(f"{exc}; " + "; ".join(
                    f"{c.name} exited with code {c.process.returncode}: {c.error_text()}"
                    for c in dead)) from exc
            raise
        finally:
            undo()
            client.end_flight()
            recorder.close()
        if spec.model == Model.RIGID_BODY.value:  # telemetry has no model: the stack's
            traj = dataclasses.replace(traj, model=Model.RIGID_BODY)
        assert running.stack.sim is not None
        return traj, running.stack.sim.process.pid

    async def _stack_for(self, spec: ScenarioFile) -> _Running:
        """The running stack of ``spec``'s key, started (and an old one stopped) if needed."""
        from gcs.fly import START_TIMEOUT_S as HEARTBEAT_TIMEOUT_S
        from gcs.fly import vehicle_file_for, vehicle_gains

        key = stack_key(spec)
        running = self._running.pop(key, None)
        if running is not None and running.alive:
            self._running[key] = running  # most recently used last
            return running
        if running is not None:  # a child died since the last flight: a new stack
            await self._stop(running)
        while len(self._running) >= max(1, self.max_stacks):
            old = self._running.pop(next(iter(self._running)))
            await self._stop(old)
        assert self.workdir is not None
        vehicle = spec.vehicle(self.vehicle_file)
        vehicle_args: list[str] = []
        if spec.vehicle_overrides or self.vehicle_file is not None:
            file = vehicle_file_for(spec, self.vehicle_file, self.workdir / "vehicles")
            vehicle_args = ["--vehicle", str(file)]
        client = await _FlightClient(("127.0.0.1", 0)).open()
        stack = Stack(gcs_port=client.local[1], lockstep=True,
                      sim_args=["--model", key[0], *vehicle_args], autopilot_args=vehicle_args)
        try:
            await stack.start()
            await client.wait_heartbeat(HEARTBEAT_TIMEOUT_S)
            gains = await vehicle_gains(client)
        except BaseException:
            client.close()
            await stack.stop()
            raise
        client.end_flight()
        running = _Running(stack, client, vehicle, gains)
        self._running[key] = running
        return running

    async def _stop(self, running: _Running) -> None:
        running.client.close()
        await running.stack.stop()

    async def close(self) -> None:
        """Stop every stack (autopilot, then simulator); remove a temporary workdir."""
        while self._running:
            await self._stop(self._running.pop(next(iter(self._running))))
        if self._own_workdir and self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)

    async def __aenter__(self) -> FlightStack:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class SitlSession:
    """A :class:`FlightStack` for synchronous code: its loop runs in a background thread.

    ``SitlSession(workdir=..., vehicle_file=..., in_process=False)``; :meth:`fly` blocks
    until the flight is flown; :meth:`close` stops the stacks, then the loop.
    """

    def __init__(self, **stack_kwargs: Any) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True,
                                       name="sitl-session")
        self.thread.start()
        self.stack = FlightStack(**stack_kwargs)
        self.closed = False

    def _call(self, coro: Coroutine[Any, Any, T], timeout_s: float | None = None) -> T:
        future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return future.result(timeout_s)
        except BaseException:
            future.cancel()
            raise

    @property
    def workdir(self) -> Path:
        """Where the flights' files go."""
        assert self.stack.workdir is not None
        return self.stack.workdir

    def resolve(self, scenario_or_path: str | Path | ScenarioFile,
                **overrides: Any) -> ScenarioFile:
        """As :meth:`FlightStack.resolve`."""
        return self.stack.resolve(scenario_or_path, **overrides)

    def fly(self, scenario_or_path: str | Path | ScenarioFile, *,
            tlog_path: str | Path | None = None, plot_path: str | Path | None = None,
            **overrides: Any) -> Flight:
        """As :meth:`FlightStack.fly`, blocking."""
        if self.closed:
            raise RuntimeError("the SITL session is closed")
        return self._call(self.stack.fly(scenario_or_path, tlog_path=tlog_path,
                                         plot_path=plot_path, **overrides))

    def close(self) -> None:
        """Stop the stacks and the loop (once)."""
        if self.closed:
            return
        self.closed = True
        try:
            with contextlib.suppress(TimeoutError):
                self._call(self.stack.close(), START_TIMEOUT_S)
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10.0)
            if not self.thread.is_alive():
                self.loop.close()

    def __enter__(self) -> SitlSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
