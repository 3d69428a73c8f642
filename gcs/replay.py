"""``gcs replay`` (send a log's frames again) and ``gcs check-replay`` (re-run the law).

``replay LOG --to udp:HOST:PORT --speed X`` sends the recorded frames, unchanged, to a UDP
address with the recorded timing scaled by ``1/X``; frames recorded at the same instant go
out in one datagram (at most 1400 bytes), as the autopilot sends them.

``check-replay LOG`` checks a flight log of the autopilot against the law.  The log holds,
for each control step and in this order, the simulator's ATTITUDE_QUATERNION (component
25: the AHRS sample, float32 values the law used exactly), then the autopilot's
(component 1) ATTITUDE_TARGET (the reference q and normalised thrust used), its
BA_CONTROLLER_STATUS (``gamma_unsat_nm``, ``gamma_nm``) and HIL_ACTUATOR_CONTROLS
(``controls[0:4]`` the motor commands, ``mode & 128`` armed), in any order after the
sample; and a PARAM_VALUE of every parameter at the start and after each change.  Each
step is recomputed as the autopilot computes it::

    out = AttitudeController(BoundedLaw(Gains(kappa, rho, gamma_max),
                                        sign_selection=bool(ATT_SIGN_SEL)),
                             vehicle.geometry).step(q, omega, q_ref, thrust * 4 b s_max^2)

and compared, after rounding to float32 (what the log can hold), with the logged motor
commands (zero when disarmed), ``gamma_nm`` and ``gamma_unsat_nm``: an exact log gives a
largest deviation of 0 or one float32 ulp.  :func:`check_steps` is the pure comparison
over decoded records.
"""

from __future__ import annotations

import argparse
import array
import asyncio
import math
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from airframe.vehicle import Vehicle, load_vehicle
from autopilot.controller import AttitudeController
from autopilot.gain_params import LAW_PARAM_NAMES, SIGN_SEL, gains_from
from autopilot.law import BoundedLaw, GainError
from gcs.connection import udp_address
from gcs.shell import ToolError, stop_signals, wait_stop
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID
from mavlink_dialect.params_wire import param_name, param_value
from mavlink_dialect.tlog import TlogRecord, read_tlog
from mavlink_dialect.udp_link import DATAGRAM_MAX_BYTES

ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class ReplayError(ToolError):
    """The log cannot be checked (no control steps, parameters missing or invalid)."""


def _warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


CHECK_TYPES = ("PARAM_VALUE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "BA_CONTROLLER_STATUS",
               "HIL_ACTUATOR_CONTROLS")


def load_records(path: str, types: Sequence[str] | None = None) -> list[TlogRecord]:
    """The records of a log (of ``types`` only); damage reported on stderr, one line each."""
    return list(read_tlog(path, on_warning=_warn, types=types))


# ----------------------------------------------------------------------------- replay
def batches(records: Sequence[TlogRecord], max_bytes: int = DATAGRAM_MAX_BYTES
            ) -> Iterator[tuple[int, bytes]]:
    """``(t_us, datagram)``: consecutive frames of one instant joined up to ``max_bytes``."""
    t_us: int | None = None
    parts: list[bytes] = []
    size = 0
    for rec in records:
        if parts and (rec.t_us != t_us or size + len(rec.raw) > max_bytes):
            yield t_us, b"".join(parts)  # type: ignore[misc]
            parts, size = [], 0
        t_us = rec.t_us
        parts.append(rec.raw)
        size += len(rec.raw)
    if parts:
        yield t_us, b"".join(parts)  # type: ignore[misc]


class _Sender(asyncio.DatagramProtocol):
    def error_received(self, exc: Exception) -> None:
        return  # nobody listening (yet): not an error, as for any UDP ground station


async def cmd_replay(args: argparse.Namespace) -> int:
    """``replay LOG.tlog [--to udp:HOST:PORT] [--speed X]``."""
    target = udp_address(args.to, "--to")
    records = load_records(args.log)
    if not records:
        raise ReplayError(f"{args.log}: no MAVLink records")
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(_Sender, local_addr=("0.0.0.0", 0))
    sent = frames = 0
    t_first = records[0].t_us
    try:
        with stop_signals() as stop:
            wall0 = time.monotonic()
            for t_us, datagram in batches(records):
                due = wall0 + (t_us - t_first) * 1e-6 / args.speed
                delay = due - time.monotonic()
                if delay > 0:
                    await wait_stop(stop, delay)
                if stop.is_set():
                    break
                transport.sendto(datagram, target)
                sent += 1
            frames = sum(1 for _ in records)
    finally:
        transport.close()
    span = (records[-1].t_us - t_first) * 1e-6
    print(f"replayed {frames} frames in {sent} datagrams ({span:.1f} s of log at x{args.speed:g})"
          f" to udp:{target[0]}:{target[1]}")
    return 0


# ----------------------------------------------------------------------------- check-replay
@dataclass(frozen=True, slots=True)
class ControlStep:
    """One logged control step: what the law was given and what the autopilot output."""

    t_us: int
    q: tuple[float, float, float, float]
    omega_rad_s: tuple[float, float, float]
    q_ref: tuple[float, float, float, float]
    thrust: float
    gamma_unsat_nm: tuple[float, float, float]
    gamma_nm: tuple[float, float, float]
    commands: tuple[float, float, float, float]
    armed: bool
    params: tuple[tuple[str, float], ...]


@dataclass
class _Pending:
    t_us: int
    q: tuple[float, float, float, float]
    omega: tuple[float, float, float]
    params: tuple[tuple[str, float], ...]
    target: Any = None
    status: Any = None
    actuators: Any = None


def control_steps(records: Iterable[TlogRecord], *, sim_component: int = SIM_COMPONENT_ID,
                  vehicle_component: int = AUTOPILOT_COMPONENT_ID,
                  incomplete: list[int] | None = None) -> Iterator[ControlStep]:
    """The control steps of a log, each with the law parameters in force.

    A step opens at each ATTITUDE_QUATERNION from ``sim_component`` and closes when the
    vehicle's ATTITUDE_TARGET, BA_CONTROLLER_STATUS and HIL_ACTUATOR_CONTROLS after it
    have all been seen (the first of each).  The times of steps that never close are
    appended to ``incomplete``.
    """
    params: dict[str, float] = {}
    frozen: tuple[tuple[str, float], ...] = ()
    pending: _Pending | None = None
    for rec in records:
        msg = rec.msg
        kind = msg.get_type()
        comp = msg.get_srcComponent()
        if kind == "PARAM_VALUE" and comp == vehicle_component:
            name = param_name(msg)
            if name in LAW_PARAM_NAMES:
                params[name] = param_value(msg)
                frozen = tuple(sorted(params.items()))
            continue
        if kind == "ATTITUDE_QUATERNION" and comp == sim_component:
            if pending is not None and incomplete is not None:
                incomplete.append(pending.t_us)
            pending = _Pending(rec.t_us, (msg.q1, msg.q2, msg.q3, msg.q4),
                               (msg.rollspeed, msg.pitchspeed, msg.yawspeed), frozen)
            continue
        if pending is None or comp != vehicle_component:
            continue
        if kind == "ATTITUDE_TARGET" and pending.target is None:
            pending.target = msg
        elif kind == "BA_CONTROLLER_STATUS" and pending.status is None:
            pending.status = msg
        elif kind == "HIL_ACTUATOR_CONTROLS" and pending.actuators is None:
            pending.actuators = msg
        else:
            continue
        if pending.target is not None and pending.status is not None \
                and pending.actuators is not None:
            p, tgt, st, act = pending, pending.target, pending.status, pending.actuators
            yield ControlStep(
                p.t_us, p.q, p.omega, tuple(tgt.q), float(tgt.thrust),  # type: ignore[arg-type]
                tuple(st.gamma_unsat_nm), tuple(st.gamma_nm),  # type: ignore[arg-type]
                tuple(act.controls[:4]), bool(act.mode & ARMED_FLAG), p.params)  # type: ignore[arg-type]
            pending = None
    if pending is not None and incomplete is not None:
        incomplete.append(pending.t_us)


@dataclass(frozen=True, slots=True)
class Deviation:
    """The largest deviation found: where and of what."""

    value: float
    quantity: str
    index: int
    step: int
    t_us: int
    recomputed: float
    logged: float


@dataclass
class ReplayCheck:
    """Result of :func:`check_steps`."""

    steps: int = 0
    armed_steps: int = 0
    param_sets: int = 0
    incomplete: int = 0
    worst: Deviation | None = None
    by_quantity: dict[str, float] = field(default_factory=dict)

    @property
    def max_deviation(self) -> float:
        """The largest absolute deviation (0 when no step)."""
        return self.worst.value if self.worst is not None else 0.0


def _f32(values: Sequence[float]) -> list[float]:
    """Rounded to float32 as the log holds them (NaN as the autopilot sends it: 0)."""
    return array.array("f", [0.0 if math.isnan(v) else v for v in values]).tolist()


def _controller(params: tuple[tuple[str, float], ...], vehicle: Vehicle) -> AttitudeController:
    p = dict(params)
    missing = [n for n in LAW_PARAM_NAMES if n not in p]
    if missing:
        raise ReplayError(f"the log has no PARAM_VALUE of {', '.join(missing)} before its "
                          "first control step")
    try:
        gains = gains_from(p)
    except GainError as exc:
        raise ReplayError(f"the logged gains are not valid: {exc}") from None
    law = BoundedLaw(gains, sign_selection=bool(p[SIGN_SEL]))
    return AttitudeController(law, vehicle.geometry)


def check_steps(steps: Iterable[ControlStep], vehicle: Vehicle) -> ReplayCheck:
    """Recompute every step and keep the largest deviation from the log (pure)."""
    geo = vehicle.geometry
    max_thrust_n = geo.max_thrust_n
    result = ReplayCheck()
    controllers: dict[tuple[tuple[str, float], ...], AttitudeController] = {}
    for k, s in enumerate(steps):
        ctrl = controllers.get(s.params)
        if ctrl is None:
            ctrl = controllers[s.params] = _controller(s.params, vehicle)
        out = ctrl.step(s.q, s.omega_rad_s, s.q_ref, s.thrust * max_thrust_n)
        commands = out.motor_commands if s.armed else (0.0, 0.0, 0.0, 0.0)
        for name, recomputed, logged in (
                ("motor command", _f32(commands), s.commands),
                ("gamma_nm", _f32(out.law.gamma_nm), s.gamma_nm),
                ("gamma_unsat_nm", _f32(out.law.demand_nm), s.gamma_unsat_nm)):
            for i, (a, b) in enumerate(zip(recomputed, logged, strict=True)):
                dev = abs(a - b) if math.isfinite(b) else math.inf
                if dev > result.by_quantity.get(name, -1.0):
                    result.by_quantity[name] = dev
                if result.worst is None or dev > result.worst.value:
                    result.worst = Deviation(dev, name, i, k, s.t_us, a, b)
        result.steps += 1
        result.armed_steps += s.armed
    result.param_sets = len(controllers)
    return result


def check_records(records: Iterable[TlogRecord], vehicle: Vehicle) -> ReplayCheck:
    """:func:`check_steps` over the steps of a decoded log."""
    incomplete: list[int] = []
    result = check_steps(control_steps(records, incomplete=incomplete), vehicle)
    result.incomplete = len(incomplete)
    return result


async def cmd_check_replay(args: argparse.Namespace) -> int:
    """``check-replay LOG.tlog [--vehicle FILE] [--tolerance X]``."""
    vehicle = load_vehicle(args.vehicle)
    result = check_records(load_records(args.log, CHECK_TYPES), vehicle)
    if result.steps == 0:
        raise ReplayError(f"{args.log}: no complete control step (simulator "
                          "ATTITUDE_QUATERNION + ATTITUDE_TARGET, BA_CONTROLLER_STATUS, "
                          "HIL_ACTUATOR_CONTROLS)")
    print(f"{result.steps} control steps ({result.armed_steps} armed, {result.param_sets} "
          f"parameter set{'s' if result.param_sets != 1 else ''}"
          + (f", {result.incomplete} incomplete skipped" if result.incomplete else "") + ")")
    for name, dev in result.by_quantity.items():
        print(f"  largest deviation of {name}: {dev:.3g}")
    w = result.worst
    assert w is not None
    verdict = "PASS" if w.value <= args.tolerance else "FAIL"
    print(f"{verdict}: largest deviation {w.value:.3g} (tolerance {args.tolerance:g}): "
          f"{w.quantity}[{w.index}] at step {w.step}, t = {w.t_us * 1e-6:.6f} s: recomputed "
          f"{w.recomputed!r}, logged {w.logged!r}")
    return 0 if w.value <= args.tolerance else 1
