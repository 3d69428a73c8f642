"""The ground-station subcommands that talk to one vehicle, and what they share.

Every command listens where a ground station listens (``--connect udp:HOST:PORT``, default
``udp:127.0.0.1:14550``, QGroundControl's port), takes as its vehicle the first system that
sends a HEARTBEAT from component 1 (``--system-id`` to pick one), and from then on sends a
ground-station HEARTBEAT every second, as QGroundControl does.

Commands: ``arm``, ``disarm``, ``mode``, ``param``, ``attitude``, ``track``, ``disturb``
(``watch``, ``record``, ``replay``, ``check-replay`` and ``plot`` have their own modules).

Exit codes: 0 done; 1 refused by the vehicle, no answer, or no vehicle; 2 bad arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import time
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot import modes
from autopilot import quaternion as quat
from gcs.client import GcsClient, LinkTimeout
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import positive_float_arg
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC
from mavlink_dialect.fields import text_of
from mavlink_dialect.links import Address, Link, parse_endpoint
from mavlink_dialect.params_wire import ParamType, decode_wire, encode_wire
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.scenarios import Reference

DEFAULT_CONNECT = "udp:127.0.0.1:14550"
DEFAULT_TIMEOUT_S = 10.0
GCS_HEARTBEAT_S = 1.0
VEHICLE_COMPONENT = 1
PARAM_TIMEOUT_S = 1.0
PARAM_RETRIES = 3
STATUSTEXT_GRACE_S = 0.2
DISTURB_ANSWER_S = 2.0
AXES = ("roll", "pitch", "yaw")
_M = mavlink


class ToolError(RuntimeError):
    """The vehicle refused, did not answer, or is not there (exit code 1)."""


class UsageError(ValueError):
    """Options that do not go together (exit code 2)."""


# ----------------------------------------------------------------------------- the link
class VehicleClient(GcsClient):
    """:class:`GcsClient` that can pick its vehicle by system id and tap every message.

    ``want_system``: only a HEARTBEAT from this system (component 1) selects the vehicle;
    once selected, messages from other systems are not delivered to subscribers.
    ``tap(msg)`` sees every message received, before any filtering.
    """

    def __init__(self, local: Address, *, want_system: int | None = None,
                 tap: Callable[[Any], None] | None = None) -> None:
        self.want_system = want_system
        self.tap = tap
        self.selected = False
        self._beat: asyncio.Task[None] | None = None
        super().__init__(local)

    def _on_message(self, msg: Any, link: Link, address: Address | None) -> None:
        if self.tap is not None:
            self.tap(msg)
        source = msg.get_srcSystem()
        if not self.selected:
            if self.want_system is not None and source != self.want_system:
                return
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == VEHICLE_COMPONENT:
                self.selected = True
                self.vehicle = address
                self.link.remote = address
                self.target_system = source
                self._heartbeat.set()
                self._beat = asyncio.get_running_loop().create_task(self._heartbeats())
        elif source != self.target_system:
            return
        kind = msg.get_type()
        for fn in (*self._subscribers.get(kind, ()), *self._subscribers.get("*", ())):
            fn(msg)

    async def _heartbeats(self) -> None:
        while True:
            self.send(_M.MAVLink_heartbeat_message(
                _M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, _M.MAV_STATE_ACTIVE, 3))
            await asyncio.sleep(GCS_HEARTBEAT_S)

    def close(self) -> None:
        """Stop the heartbeats and close the socket."""
        if self._beat is not None:
            self._beat.cancel()
            self._beat = None
        super().close()


def add_link_options(p: argparse.ArgumentParser) -> None:
    """``--connect``, ``--system-id`` and ``--timeout``."""
    p.add_argument("--connect", metavar="URL", default=DEFAULT_CONNECT,
                   help=f"where to listen for the vehicle (default {DEFAULT_CONNECT})")
    p.add_argument("--system-id", type=int, choices=range(1, 256), metavar="1..255",
                   help="the vehicle's system id (default: the first heard)")
    p.add_argument("--timeout", type=positive_seconds, default=DEFAULT_TIMEOUT_S,
                   metavar="S", help=f"wait this long for the vehicle (default "
                   f"{DEFAULT_TIMEOUT_S:g} s)")


def positive_seconds(text: str) -> float:
    """Argparse type: a finite duration > 0 (s)."""
    return positive_float_arg(text)


def listen_address(url: str) -> Address:
    """The local UDP address of ``--connect`` (ValueError if not ``udp:``)."""
    scheme, address = parse_endpoint(url)
    if scheme != "udp":
        raise UsageError(f"--connect must be a udp: address, got {url!r}")
    return address


@contextlib.asynccontextmanager
async def vehicle_link(args: argparse.Namespace, *,
                       tap: Callable[[Any], None] | None = None) -> AsyncIterator[VehicleClient]:
    """Open the link of ``--connect`` and wait for the vehicle's HEARTBEAT."""
    local = listen_address(args.connect)
    client = VehicleClient(local, want_system=args.system_id, tap=tap)
    try:
        await client.open()
    except OSError as exc:
        raise ToolError(f"cannot listen on udp:{local[0]}:{local[1]}: "
                        f"{exc.strerror or exc}") from None
    try:
        try:
            await client.wait_heartbeat(args.timeout)
        except LinkTimeout as exc:
            which = f"system {args.system_id}" if args.system_id else "vehicle"
            raise ToolError(str(exc).replace("vehicle", which, 1)) from None
        yield client
    finally:
        client.close()


# ----------------------------------------------------------------------------- helpers
def result_name(result: int) -> str:
    """``MAV_RESULT`` name without its prefix, e.g. ``ACCEPTED``."""
    entry = _M.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"result {result}"


def mode_text(custom_mode: int) -> str:
    """PX4 name of a HEARTBEAT ``custom_mode``, e.g. ``AUTO.LOITER``."""
    return modes.describe(*modes.split_custom_mode(int(custom_mode)))


class TextLog:
    """STATUSTEXTs received while it is subscribed (chunks joined)."""

    def __init__(self, client: GcsClient) -> None:
        self.texts: list[str] = []
        self._assembler = StatusTextAssembler()
        self._undo = client.subscribe("STATUSTEXT", self._take)

    def _take(self, msg: Any) -> None:
        got = self._assembler.add(msg)
        if got is not None:
            self.texts.append(got[1])

    def close(self) -> None:
        """Unsubscribe."""
        self._undo()

    def matching(self, needle: str) -> list[str]:
        """Texts that contain ``needle``."""
        return [t for t in self.texts if needle in t]


@contextlib.contextmanager
def stop_signals() -> Any:
    """An event set by SIGINT or SIGTERM (a clean stop), handlers removed afterwards."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
    try:
        yield stop
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


async def wait_stop(stop: asyncio.Event, duration_s: float | None) -> None:
    """Until ``stop`` is set or ``duration_s`` has passed (None: no limit)."""
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), duration_s)


async def run_command(client: GcsClient, what: str, command: int,
                      params: Sequence[float]) -> int:
    """COMMAND_LONG with ACK; prints the result and any STATUSTEXT; returns the exit code."""
    texts = TextLog(client)
    try:
        try:
            result = await client.command_long(command, params)
        except LinkTimeout as exc:
            raise ToolError(f"{what}: {exc}") from None
        await asyncio.sleep(STATUSTEXT_GRACE_S)
    finally:
        texts.close()
    print(f"{what}: {result_name(result)}")
    if result != _M.MAV_RESULT_ACCEPTED:
        for text in texts.texts:
            print(f"vehicle: {text}")
        return 1
    return 0


# ----------------------------------------------------------------------------- arm, mode
async def cmd_arm(args: argparse.Namespace) -> int:
    """``arm`` / ``disarm [--force]``: MAV_CMD_COMPONENT_ARM_DISARM."""
    arm = args.command == "arm"
    params = (1.0 if arm else 0.0, FORCE_ARM_DISARM_MAGIC if getattr(args, "force", False) else 0.0)
    async with vehicle_link(args) as client:
        return await run_command(client, "ARM" if arm else "DISARM",
                                 _M.MAV_CMD_COMPONENT_ARM_DISARM, params)


def mode_arg(text: str) -> modes.FlightMode:
    """Argparse type: ``stabilized``, ``offboard`` or ``hold``."""
    try:
        return modes.parse_mode_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def do_set_mode_params(mode: modes.FlightMode) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE p1..p3 for a PX4 custom mode."""
    return (float(_M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode.main_mode),
            float(mode.sub_mode))


async def cmd_mode(args: argparse.Namespace) -> int:
    """``mode NAME``: MAV_CMD_DO_SET_MODE with the PX4 main and sub mode."""
    mode: modes.FlightMode = args.mode
    async with vehicle_link(args) as client:
        return await run_command(client, f"MODE {mode.px4_name}", _M.MAV_CMD_DO_SET_MODE,
                                 do_set_mode_params(mode))


# ----------------------------------------------------------------------------- parameters
@dataclass(frozen=True, slots=True)
class ParamValue:
    """A decoded PARAM_VALUE."""

    name: str
    value: int | float
    type: int
    index: int
    count: int

    @property
    def type_name(self) -> str:
        """``INT32``, ``REAL32``, ..."""
        entry = _M.enums["MAV_PARAM_TYPE"].get(self.type)
        return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry else f"type {self.type}"

    @property
    def text(self) -> str:
        """The value as a GCS shows it (float32 shortest form for REAL32)."""
        if isinstance(self.value, int):
            return str(self.value)
        return str(np.float32(self.value))


def param_from_message(msg: Any) -> ParamValue:
    """Decode PARAM_VALUE (byte-wise INT32, as PX4; other types shown as REAL32)."""
    kind = int(msg.param_type)
    value: int | float
    if kind == ParamType.INT32:
        value = int(decode_wire(msg.param_value, ParamType.INT32))
    else:
        value = float(msg.param_value)
    return ParamValue(text_of(msg.param_id), value, kind, int(msg.param_index),
                      int(msg.param_count))


async def _request(client: GcsClient, send: Callable[[], None],
                   match: Callable[[Any], bool], what: str) -> Any:
    """Send, wait for the matching PARAM_VALUE (or PARAM_ERROR), retried on silence."""
    for _ in range(PARAM_RETRIES):
        waiter = asyncio.create_task(client.wait_message("PARAM_VALUE", PARAM_TIMEOUT_S, match))
        error = asyncio.create_task(client.wait_message("PARAM_ERROR", PARAM_TIMEOUT_S, match))
        await asyncio.sleep(0)
        send()
        done, pending = await asyncio.wait({waiter, error},
                                           return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in done:
            if task.exception() is None:
                return task.result()
    raise ToolError(f"no answer to {what} after {PARAM_RETRIES} tries")


def _by_name(name: str) -> Callable[[Any], bool]:
    return lambda m: text_of(m.param_id) == name


async def read_param(client: GcsClient, name: str) -> ParamValue:
    """PARAM_REQUEST_READ by name; ToolError if unknown or no answer."""
    def send() -> None:
        client.send(_M.MAVLink_param_request_read_message(
            client.target_system, client.target_component, name.encode(), -1))

    msg = await _request(client, send, _by_name(name), f"PARAM_REQUEST_READ {name}")
    if msg.get_type() == "PARAM_ERROR":
        raise ToolError(f"unknown parameter {name}")
    return param_from_message(msg)


async def list_params(client: GcsClient, *, quiet_s: float = 0.3) -> list[ParamValue]:
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for the missing ones (as QGC)."""
    got: dict[int, ParamValue] = {}
    count: list[int] = []
    arrived = asyncio.Event()

    def take(msg: Any) -> None:
        p = param_from_message(msg)
        if 0 <= p.index < 65535:
            got[p.index] = p
            count.append(p.count)
            arrived.set()

    undo = client.subscribe("PARAM_VALUE", take)
    try:
        for _ in range(PARAM_RETRIES):  # the list itself, until something arrives
            client.send(_M.MAVLink_param_request_list_message(client.target_system,
                                                               client.target_component))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(arrived.wait(), PARAM_TIMEOUT_S)
                break
        else:
            raise ToolError(f"no PARAM_VALUE after {PARAM_RETRIES} PARAM_REQUEST_LIST")
        while True:  # until the list goes quiet
            arrived.clear()
            try:
                await asyncio.wait_for(arrived.wait(), quiet_s)
            except TimeoutError:
                break
        total = max(count)
        for index in range(total):
            if index in got:
                continue

            def send(i: int = index) -> None:
                client.send(_M.MAVLink_param_request_read_message(
                    client.target_system, client.target_component, b"", i))

            await _request(client, send, lambda m, i=index: m.param_index == i,
                           f"PARAM_REQUEST_READ index {index}")
    finally:
        undo()
    return [got[i] for i in sorted(got)]


def param_value_arg(text: str, kind: int) -> int | float:
    """The VALUE of ``param set`` for a parameter of MAV_PARAM_TYPE ``kind``."""
    try:
        number = float(text)
    except ValueError:
        raise UsageError(f"not a number: {text!r}") from None
    if not math.isfinite(number):
        raise UsageError(f"not a finite number: {text!r}")
    if kind == ParamType.INT32:
        if not number.is_integer():
            raise UsageError(f"the parameter is an INT32: {text!r} is not an integer")
        return int(number)
    return number


async def set_param(client: GcsClient, name: str, text: str) -> tuple[ParamValue, bool,
                                                                       list[str]]:
    """PARAM_SET (type from a read first), then the echo.

    Returns ``(echo, accepted, statustexts)``; ``accepted`` is False when the echoed
    value is not the one asked for (the vehicle refused it).
    """
    current = await read_param(client, name)
    value = param_value_arg(text, current.type)
    if current.type in (ParamType.INT32, ParamType.REAL32):
        try:
            wire = encode_wire(value, ParamType(current.type))
        except ValueError as exc:
            raise UsageError(f"{name}: {exc}") from None
        wanted: int | float = decode_wire(wire, ParamType(current.type))
    else:
        wire = float(value)
        wanted = float(np.float32(value))
    texts = TextLog(client)
    try:
        def send() -> None:
            client.send(_M.MAVLink_param_set_message(
                client.target_system, client.target_component, name.encode(), wire,
                current.type))

        msg = await _request(client, send, _by_name(name), f"PARAM_SET {name}")
        await asyncio.sleep(STATUSTEXT_GRACE_S if texts.texts == [] else 0.0)
    finally:
        texts.close()
    if msg.get_type() == "PARAM_ERROR":
        raise ToolError(f"unknown parameter {name}")
    echo = param_from_message(msg)
    return echo, echo.value == wanted, texts.texts


def format_params(params: Sequence[ParamValue]) -> str:
    """Aligned ``NAME VALUE TYPE`` lines."""
    width = max((len(p.name) for p in params), default=4)
    vwidth = max((len(p.text) for p in params), default=5)
    return "\n".join(f"{p.name:<{width}}  {p.text:>{vwidth}}  {p.type_name}" for p in params)


async def cmd_param(args: argparse.Namespace) -> int:
    """``param list | get NAME | set NAME VALUE``."""
    async with vehicle_link(args) as client:
        if args.action == "list":
            params = await list_params(client)
            print(format_params(params))
            total = params[0].count if params else 0
            if len(params) < total:
                raise ToolError(f"got {len(params)} of {total} parameters")
            return 0
        if args.action == "get":
            print(format_params([await read_param(client, args.name)]))
            return 0
        echo, accepted, texts = await set_param(client, args.name, args.value)
        print(format_params([echo]))
        if not accepted:
            reason = next((t for t in texts if args.name in t), texts[0] if texts else None)
            print(f"refused: {args.name} stays {echo.text}"
                  + (f" ({reason})" if reason else ""))
            return 1
        return 0


# ----------------------------------------------------------------------------- setpoints
def euler_deg_quaternion(roll_deg: float, pitch_deg: float, yaw_deg: float
                         ) -> tuple[float, float, float, float]:
    """Quaternion (body FRD to NED, ZYX Euler) of angles in degrees."""
    q = quat.from_euler_zyx(math.radians(roll_deg), math.radians(pitch_deg),
                            math.radians(yaw_deg))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


@dataclass(frozen=True, slots=True)
class TrackProfile:
    """A reference on one axis, ``sine`` or ``step``.

    ``sine``: ``offset + amplitude sin(2 pi t / period)``, as
    :class:`sitl.scenarios.Reference`; ``step``: a square wave, ``offset + amplitude`` for
    the first half of each period, ``offset - amplitude`` for the second.
    """

    axis: str
    offset_deg: float
    amplitude_deg: float
    period_s: float
    profile: str = "sine"

    def euler_deg(self, t_s: float) -> tuple[float, float, float]:
        """Reference roll, pitch, yaw (deg) at ``t_s`` (s) after the start."""
        i = AXES.index(self.axis)
        if self.profile == "sine":
            offset = [0.0, 0.0, 0.0]
            amplitude = [0.0, 0.0, 0.0]
            offset[i], amplitude[i] = self.offset_deg, self.amplitude_deg
            ref = Reference(offset_deg=tuple(offset), amplitude_deg=tuple(amplitude),  # type: ignore[arg-type]
                            period_s=self.period_s)
            return ref.euler_deg(t_s)
        sign = 1.0 if math.fmod(max(t_s, 0.0), self.period_s) < 0.5 * self.period_s else -1.0
        out = [0.0, 0.0, 0.0]
        out[i] = self.offset_deg + sign * self.amplitude_deg
        return (out[0], out[1], out[2])

    def quaternion(self, t_s: float) -> tuple[float, float, float, float]:
        """Reference quaternion at ``t_s``."""
        return euler_deg_quaternion(*self.euler_deg(t_s))


async def stream_setpoints(client: GcsClient, reference: Callable[[float], Sequence[float]],
                           *, thrust: float | None, rate_hz: float, duration_s: float | None,
                           offboard: bool) -> int:
    """Send SET_ATTITUDE_TARGET at ``rate_hz`` until stopped; optionally enter OFFBOARD.

    The OFFBOARD request goes out once a few setpoints have been sent (PX4 refuses it
    before).  Returns the number of setpoints sent.
    """
    period = 1.0 / rate_hz
    sent = 0
    with stop_signals() as stop:
        t0 = time.monotonic()
        end = None if duration_s is None else t0 + duration_s
        streaming = asyncio.Event()

        async def stream() -> None:
            nonlocal sent
            k = 0
            while not stop.is_set():
                now = time.monotonic()
                if end is not None and now >= end:
                    break
                boot_ms = round((now - t0) * 1000.0) % 2**32
                client.set_attitude_target(reference(now - t0), thrust, time_boot_ms=boot_ms)
                sent += 1
                if sent >= 3:
                    streaming.set()
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * period - time.monotonic()))
            stop.set()

        task = asyncio.create_task(stream())
        try:
            if offboard:
                await asyncio.wait({task, asyncio.create_task(streaming.wait())},
                                   return_when=asyncio.FIRST_COMPLETED)
                if not stop.is_set():
                    code = await run_command(client, "MODE OFFBOARD", _M.MAV_CMD_DO_SET_MODE,
                                             do_set_mode_params(modes.FlightMode.OFFBOARD))
                    if code != 0:
                        raise ToolError("the vehicle refused OFFBOARD")
            await task
        finally:
            stop.set()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    return sent


async def cmd_attitude(args: argparse.Namespace) -> int:
    """``attitude``: stream a constant attitude setpoint."""
    q = euler_deg_quaternion(args.roll, args.pitch, args.yaw)
    async with vehicle_link(args) as client:
        sent = await stream_setpoints(client, lambda t: q, thrust=args.thrust,
                                      rate_hz=args.rate_hz, duration_s=args.duration,
                                      offboard=args.offboard)
    print(f"sent {sent} SET_ATTITUDE_TARGET (roll {args.roll:g}, pitch {args.pitch:g}, "
          f"yaw {args.yaw:g} deg; q = {', '.join(f'{v:.6f}' for v in q)})")
    return 0


async def cmd_track(args: argparse.Namespace) -> int:
    """``track``: stream a sine or step reference on one axis."""
    profile = TrackProfile(args.axis, args.offset, args.amplitude, args.period, args.profile)
    async with vehicle_link(args) as client:
        sent = await stream_setpoints(client, profile.quaternion, thrust=args.thrust,
                                      rate_hz=args.rate_hz, duration_s=args.duration,
                                      offboard=args.offboard)
    print(f"sent {sent} SET_ATTITUDE_TARGET ({args.profile} on {args.axis}: offset "
          f"{args.offset:g} deg, amplitude {args.amplitude:g} deg, period {args.period:g} s)")
    return 0


# ----------------------------------------------------------------------------- disturbance
async def cmd_disturb(args: argparse.Namespace) -> int:
    """``disturb``: BA_DISTURBANCE, or MAV_CMD_BA_DISTURBANCE with its ACK (``--via command``).

    The simulator confirms a BA_DISTURBANCE with a STATUSTEXT ``sim: disturbance ...``
    (forwarded by the autopilot); it is waited for and printed.
    """
    torque, force = args.torque, args.force
    if args.via == "command" and (args.frame != "body" or args.at is not None):
        raise UsageError("--via command applies a body-frame disturbance now: "
                         "no --frame world, no --at")
    frame = (_M.BA_DISTURBANCE_FRAME_WORLD_NED if args.frame == "world"
             else _M.BA_DISTURBANCE_FRAME_BODY_FRD)
    async with vehicle_link(args) as client:
        texts = TextLog(client)
        try:
            if args.via == "command":
                code = await run_command(client, "BA_DISTURBANCE command",
                                         _M.MAV_CMD_BA_DISTURBANCE,
                                         (*torque, *force, args.duration))
            else:
                start_us = 0 if args.at is None else round(args.at * 1e6)
                client.disturbance(torque, force, duration_s=args.duration,
                                   start_time_usec=start_us, frame=frame)
                code = 0
            deadline = time.monotonic() + DISTURB_ANSWER_S
            while time.monotonic() < deadline and not texts.matching("disturbance"):
                await asyncio.sleep(0.02)
        finally:
            texts.close()
    answers = texts.matching("disturbance")
    for text in answers:
        print(f"vehicle: {text}")
    if any("rejected" in t or "no simulator" in t for t in answers):
        return 1
    if args.via == "message" and not answers:
        raise ToolError(f"no confirmation of the disturbance within {DISTURB_ANSWER_S:g} s")
    return code
