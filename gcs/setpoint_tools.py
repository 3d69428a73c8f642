"""``attitude`` and ``track``: attitude setpoints (SET_ATTITUDE_TARGET) streamed to the vehicle.

``attitude`` holds one attitude (ZYX Euler angles in degrees); ``track`` follows a sine or
step reference on one axis (:class:`TrackProfile`).  Both stream at ``--rate-hz`` until
Ctrl-C or ``--duration``, and with ``--offboard`` switch the vehicle to OFFBOARD once the
stream has started (:func:`stream_setpoints`).  Both report what the vehicle did, from its
ATTITUDE_QUATERNION (:class:`Tracking`): the attitude reached and the error to the
setpoint at the end, the RMS and largest error over the last second; on a terminal, a
status line every second while they run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from autopilot import modes
from autopilot import quaternion as quat
from gcs.client import GcsClient
from gcs.command_tools import do_set_mode_params, run_command
from gcs.connection import vehicle_link
from gcs.progress import Progress
from gcs.shell import ToolError, stop_signals
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID
from sitl.scenarios import Reference

AXES = ("roll", "pitch", "yaw")
_M = mavlink
STATUS_PERIOD_S = 1.0
"""A status line this often on a terminal while a stream runs (s)."""
LAST_S = 1.0
"""The window of the RMS and largest errors reported at the end (s)."""


@dataclass
class Tracking:
    """The vehicle's attitude (its ATTITUDE_QUATERNION) against the setpoint when it came.

    ``samples``: ``(t_s since the stream began, q, q_setpoint)``.
    """

    reference: Callable[[float], Sequence[float]]
    t0: float = field(default_factory=time.monotonic)
    samples: list[tuple[float, tuple[float, ...], tuple[float, ...]]] = field(
        default_factory=list)

    def take(self, msg: Any) -> None:
        """An ATTITUDE_QUATERNION (the autopilot's: its AHRS estimate)."""
        if msg.get_srcComponent() != AUTOPILOT_COMPONENT_ID:
            return
        t = time.monotonic() - self.t0
        q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
        self.samples.append((t, q, tuple(float(v) for v in self.reference(t))))

    @staticmethod
    def error_deg(q: Sequence[float], q_ref: Sequence[float]) -> float:
        """Geodesic angle between the attitude and its setpoint (deg)."""
        return math.degrees(float(quat.geodesic_angle_rad(quat.error(q, q_ref))))

    def status(self) -> str:
        """The attitude now and its error, one line."""
        if not self.samples:
            return "no ATTITUDE_QUATERNION from the vehicle yet"
        t, q, q_ref = self.samples[-1]
        roll, pitch, yaw = (math.degrees(a) for a in quat.to_euler_zyx(q))
        return (f"t={t:5.1f} s  attitude roll {roll:6.1f} pitch {pitch:6.1f} yaw {yaw:6.1f} "
                f"deg, error {self.error_deg(q, q_ref):5.2f} deg")

    def summary(self) -> str:
        """The attitude reached and the errors at the end and over the last second."""
        if not self.samples:
            return "attitude reached: unknown (no ATTITUDE_QUATERNION from the vehicle)"
        t_end = self.samples[-1][0]
        last = [self.error_deg(q, r) for t, q, r in self.samples if t >= t_end - LAST_S]
        _, q, q_ref = self.samples[-1]
        roll, pitch, yaw = (math.degrees(a) for a in quat.to_euler_zyx(q))
        rms = math.sqrt(sum(e * e for e in last) / len(last))
        return (f"attitude reached: roll {roll:.2f}, pitch {pitch:.2f}, yaw {yaw:.2f} deg; "
                f"error {self.error_deg(q, q_ref):.2f} deg at the end, rms {rms:.2f} deg "
                f"and max {max(last):.2f} deg over the last {LAST_S:g} s")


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
        return quat.from_euler_deg(self.euler_deg(t_s))


async def stream_setpoints(client: GcsClient, reference: Callable[[float], Sequence[float]],
                           *, thrust: float | None, rate_hz: float, duration_s: float | None,
                           offboard: bool, tracking: Tracking | None = None) -> int:
    """Send SET_ATTITUDE_TARGET at ``rate_hz`` until stopped; optionally enter OFFBOARD.

    The OFFBOARD request goes out once a few setpoints have been sent (PX4 refuses it
    before).  ``tracking`` (its clock restarted here) gets the vehicle's attitude; on a
    terminal its status goes to stderr every second.  Returns the number of setpoints sent.
    """
    period = 1.0 / rate_hz
    sent = 0
    with stop_signals() as stop:
        t0 = time.monotonic()
        if tracking is not None:
            tracking.t0 = t0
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
                if tracking is not None:
                    progress.update(tracking.status())
                if sent >= 3:
                    streaming.set()
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * period - time.monotonic()))
            stop.set()

        progress = Progress(STATUS_PERIOD_S)
        undo = (lambda: None) if tracking is None else client.subscribe(
            "ATTITUDE_QUATERNION", tracking.take)
        seen: list[modes.FlightMode | None] = []  # the vehicle's modes, from its HEARTBEAT

        def heartbeat(msg: Any) -> None:
            if msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
                seen.append(modes.decode(msg.custom_mode))

        undo_heartbeat = client.subscribe("HEARTBEAT", heartbeat)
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
            undo()
            undo_heartbeat()
            progress.done()
    if not offboard and seen and modes.FlightMode.OFFBOARD not in seen:
        mode = seen[-1]
        print(f"note: the vehicle stayed in {'an unknown mode' if mode is None else mode.name}, "
              "not OFFBOARD, so it did not follow these setpoints: add --offboard, or switch "
              "it to OFFBOARD (gcs mode offboard) while they stream", file=sys.stderr)
    return sent


async def cmd_attitude(args: argparse.Namespace) -> int:
    """``attitude``: stream a constant attitude setpoint."""
    q = quat.from_euler_deg((args.roll, args.pitch, args.yaw))
    tracking = Tracking(lambda t: q)
    async with vehicle_link(args) as client:
        sent = await stream_setpoints(client, lambda t: q, thrust=args.thrust,
                                      rate_hz=args.rate_hz, duration_s=args.duration,
                                      offboard=args.offboard, tracking=tracking)
    print(f"sent {sent} SET_ATTITUDE_TARGET (roll {args.roll:g}, pitch {args.pitch:g}, "
          f"yaw {args.yaw:g} deg; q = {', '.join(f'{v:.6f}' for v in q)})")
    print(tracking.summary())
    return 0


async def cmd_track(args: argparse.Namespace) -> int:
    """``track``: stream a sine or step reference on one axis."""
    profile = TrackProfile(args.axis, args.offset, args.amplitude, args.period, args.profile)
    tracking = Tracking(profile.quaternion)
    async with vehicle_link(args) as client:
        sent = await stream_setpoints(client, profile.quaternion, thrust=args.thrust,
                                      rate_hz=args.rate_hz, duration_s=args.duration,
                                      offboard=args.offboard, tracking=tracking)
    print(f"sent {sent} SET_ATTITUDE_TARGET ({args.profile} on {args.axis}: offset "
          f"{args.offset:g} deg, amplitude {args.amplitude:g} deg, period {args.period:g} s)")
    print(tracking.summary())
    return 0
