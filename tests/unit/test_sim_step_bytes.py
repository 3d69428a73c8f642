"""The simulator's bytes on the wire, step by step: the fast path sends what the old one did.

:func:`stream` drives a :class:`SimCore` as :class:`sitl.server.Server` does in lockstep
(the sample on connection, then per period the events, the rotor report and the sample in
one write; a reset's answer followed by its sample) through hold, release, a disturbance,
failures (the AHRS and the barometer off, then back), a reset and a motor failure, and
returns every write.  The SHA-256 of those writes was recorded with the simulator as it was
before the per-step work of issue 15 (pymavlink messages framed one by one); the wire of
today must give the same digest, and the same frames as pymavlink's ``msg.pack`` of the
messages :meth:`SimCore.messages` still builds for readers and of the rotor report's
NAMED_VALUE_FLOAT built in this file.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from airframe.vehicle import load_vehicle
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.links import encode_frame, make_codec
from sitl.hil_messages import ROTOR_NAMES
from sitl.plant import Model
from sitl.sim_core import ROTOR_REPORT_PERIODS, ServeConfig, SimCore

VEHICLE = load_vehicle()
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED

#: Recorded before the change (``sitl`` at 38314af), one per configuration of :data:`CONFIGS`.
GOLDEN = {
    "default": "58911970cba1360e40cea41bc6b3156c95eb6449b4bbd958f062c99470e79c70",
    "no-noise": "f9b11c754cce669fbae572d368713d8253d16b5f5f4f486950451b94f5834f36",
    "test-stand": "54d262f83a433c927f49324b03ab0284b6d5215dbc7688c60d0efa39ed90fe0e",
    "rigid-body": "40de89e41a9b794b94098431e7e0ab736daab17131e42aa92daceb52c51fa2b8",
}
CONFIGS = {
    "default": ServeConfig(seed=3),
    "no-noise": ServeConfig(seed=0, noise=False, init_euler_deg=(-28.0, 13.0, -23.0)),
    "test-stand": ServeConfig(seed=5, test_stand=True, init_rates_deg_s=(20.0, -10.0, 5.0)),
    "rigid-body": ServeConfig(seed=7, model=Model.RIGID_BODY, hold=False),
}


def _from_autopilot(msg: Any) -> Any:
    msg._header = M.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)
    return msg


def _command(command: int, *params: float) -> Any:
    p = [*params] + [math.nan] * (7 - len(params))
    return _from_autopilot(M.MAVLink_command_long_message(1, SIM_COMPONENT_ID, command, 0, *p))


def _inject(unit: int, kind: int, instance: int) -> Any:
    return _command(M.MAV_CMD_INJECT_FAILURE, unit, kind, instance, 0, 0, 0, 0)


def _motors(k: int) -> list[float]:
    """Commands that roll, pitch, yaw and climb a little, changing with the period."""
    u = VEHICLE.geometry.hover_speed_rad_s(VEHICLE.hover_thrust_n) \
        / VEHICLE.geometry.max_speed_rad_s
    d = 0.02 * math.sin(0.05 * k)
    return [u + d, u - 0.5 * d, u - d + 0.01, u + 0.5 * d]


EVENTS: dict[int, Callable[[SimCore], list[Any]]] = {
    40: lambda c: c.disturbance(_from_autopilot(M.MAVLink_ba_disturbance_message(
        1, 0, 0, 0.2, [0.01, -0.02, 0.005], [0.5, -0.3, 1.0], 0))),
    70: lambda c: c.command_long(_inject(M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OFF, 0)),
    75: lambda c: c.command_long(_inject(M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OK, 0)),
    80: lambda c: c.command_long(_inject(M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_OFF, 0)),
    90: lambda c: c.command_long(_inject(M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_OK, 0)),
    100: lambda c: c.command_long(_command(M.MAV_CMD_BA_SIM_RESET)),
    140: lambda c: c.command_long(_inject(M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_SLOW, 2)),
}


def pymavlink_frame(codec: Any, msg: Any) -> bytes:
    """pymavlink's own frame of ``msg`` (``msg.pack``), the sequence number then advanced."""
    frame = bytes(msg.pack(codec))
    codec.seq = (codec.seq + 1) % 256
    return frame


def rotor_messages(core: SimCore) -> tuple[Any, ...]:
    """The rotor report as pymavlink messages, built here: four NAMED_VALUE_FLOAT, or ()."""
    p = core.plant
    if p.k % ROTOR_REPORT_PERIODS:
        return ()
    return tuple(M.MAVLink_named_value_float_message((p.t_us // 1000) % 2**32, name.encode(), w)
                 for name, w in zip(ROTOR_NAMES, core.rotor_speeds_rad_s, strict=True))


def stream(config: ServeConfig, wire: Callable[[SimCore], Sequence[Any]], n: int = 200,
           encode: Callable[[Any, Any], bytes] = encode_frame,
           rotors: Callable[[SimCore], Sequence[Any]] = SimCore.rotor_wire) -> list[bytes]:
    """Every write of ``n`` lockstep periods (see the module docstring)."""
    core = SimCore(VEHICLE, config)
    codec = make_codec(config.system_id, SIM_COMPONENT_ID)

    def write(msgs: Sequence[Any]) -> bytes:
        return b"".join(encode(codec, m) for m in msgs)

    writes = [write(wire(core))]
    for k in range(n):
        event = EVENTS.get(k)
        if event is not None:
            k0 = core.plant.k
            answer = event(core)
            writes.append(write([*answer, *(wire(core) if core.plant.k != k0 else ())]))
        if core.awaits_answer:
            armed = ARMED if k >= 12 else 0
            assert core.actuator(_from_autopilot(M.MAVLink_hil_actuator_controls_message(
                core.plant.t_us, [*_motors(k)] + [0.0] * 12, armed, 1)), lockstep=True)
        events = core.step()
        writes.append(write([*events, *rotors(core), *wire(core)]))
    return writes


def digest(writes: list[bytes]) -> str:
    h = hashlib.sha256()
    for w in writes:
        h.update(len(w).to_bytes(4, "little"))
        h.update(w)
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_wire_is_the_recorded_one(name: str) -> None:
    writes = stream(CONFIGS[name], SimCore.wire)
    assert len(writes) == 208 and sum(len(w) for w in writes) > 40_000
    assert digest(writes) == GOLDEN[name]


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_wire_is_pymavlink_packing_the_messages(name: str) -> None:
    """Frame by frame: the wire's bytes are pymavlink's ``msg.pack`` of the messages.

    Those of :meth:`SimCore.messages`, and the rotor report's built here (:func:`rotor_messages`).
    """
    fast = stream(CONFIGS[name], SimCore.wire)
    reference = stream(CONFIGS[name], SimCore.messages, encode=pymavlink_frame,
                       rotors=rotor_messages)
    assert fast == reference


def test_wire_and_messages_are_the_same_period() -> None:
    """The payloads are those of the messages readers see, type by type, in wire order."""
    core = SimCore(VEHICLE, CONFIGS["default"])
    codec, parser = make_codec(1, SIM_COMPONENT_ID), make_codec(255, 0)
    for _ in range(5):
        wire, msgs = core.wire(), core.messages()
        assert [w.get_type() for w in wire] == [m.get_type() for m in msgs] \
            == ["HIL_SENSOR", "HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION"][-len(wire):]
        for w, m in zip(wire, msgs, strict=True):  # what is read is what is sent (float32)
            (sent,) = parser.parse_buffer(encode_frame(codec, w))
            for name in m.fieldnames:
                assert getattr(sent, name) == pytest.approx(getattr(m, name), rel=1e-6), name
        assert core.sample() == msgs[-2:] and core.sample()[0] is msgs[-2]
        core.step()
