"""The lockstep step done with less interpreter work gives the same bytes and numbers (issue 15).

Each cheaper path is checked against the one it replaces: the rotor report packed once, the
RK4 written out, the barometer's block draws, the HIL_STATE_QUATERNION integer fields, the
AHRS float32 rounding, one call framing a write, the text types decoded and packed without
pymavlink, and the batch link's kept event loop.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import random
from array import array
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import BaroParams, load_vehicle
from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fastcodec_parse import decode
from mavlink_dialect.links import BatchedLink, encode_frame, make_codec
from sitl import hil_messages
from sitl.ahrs import Ahrs
from sitl.baro import Baro, due, measure
from sitl.hil_messages import (
    _INT16,
    _INT32,
    _UINT16,
    _int,
    hil_state_quaternion_fields,
    ned_to_geodetic,
    rotor_speed_payloads,
)
from sitl.integrator import rk4_step, unrolled_rk4
from sitl.plant import ZERO3, Model, Plant
from sitl.sim_core import ROTOR_REPORT_PERIODS, ServeConfig, SimCore

VEHICLE = load_vehicle()
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
fast_only = pytest.mark.skipif(not fastcodec.ENABLED, reason="BA_FASTCODEC=0: no fast codec")


def pymavlink_frames(msgs: Any, system: int = 1, component: int = 51) -> list[bytes]:
    codec = make_codec(system, component)
    out = []
    for m in msgs:
        out.append(bytes(m.pack(codec)))
        codec.seq = (codec.seq + 1) % 256
    return out


def rotor_frames(t_us: int, speeds: Any) -> list[bytes]:
    """pymavlink's frames of the rotor report, built here from its definition."""
    return pymavlink_frames([mavlink.MAVLink_named_value_float_message(
        (t_us // 1000) % 2**32, name.encode(), float(w))
        for name, w in zip(hil_messages.ROTOR_NAMES, speeds, strict=True)])


def test_the_rotor_report_packed_once_is_pymavlink_packing_the_messages() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=3, hold=False))
    u = VEHICLE.geometry.hover_speed_rad_s(VEHICLE.hover_thrust_n) \
        / VEHICLE.geometry.max_speed_rad_s
    reports = 0
    for k in range(3 * ROTOR_REPORT_PERIODS):
        packed = core.rotor_wire()
        assert len(packed) == (4 if k % ROTOR_REPORT_PERIODS == 0 else 0)
        codec = make_codec(1, 51)
        if packed:
            assert [encode_frame(codec, p) for p in packed] \
                == rotor_frames(core.plant.t_us, core.rotor_speeds_rad_s)
        reports += bool(packed)
        core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
            core.plant.t_us, [u + 0.01 * k] * 4 + [0.0] * 12, ARMED, 1), lockstep=True)
        core.step()
    assert reports == 3 and min(core.rotor_speeds_rad_s) > 100.0
    speeds = (812.25, -0.0, math.nan, 1e30)  # whatever the floats, the same frames
    for t_us in (7_000_123, 2**32 * 1000 + 5_999):  # time_boot_ms wraps at 2**32
        codec = make_codec(1, 51)
        assert [encode_frame(codec, p) for p in rotor_speed_payloads(t_us, speeds)] \
            == rotor_frames(t_us, speeds)


@pytest.mark.parametrize("n", [7, 17])
def test_the_written_out_rk4_is_rk4_step_to_the_bit(n: int) -> None:
    rng = random.Random(n)
    matrix = [[rng.uniform(-2, 2) for _ in range(n)] for _ in range(n)]

    def f(y: list[float], u: float) -> list[float]:  # some nonlinear field with an input
        return [math.sin(sum(a * b for a, b in zip(row, y, strict=True))) + u * y[i]
                for i, row in enumerate(matrix)]

    rk4 = unrolled_rk4(n)
    for _ in range(200):
        y = [rng.uniform(-3, 3) for _ in range(n)]
        h, u = rng.uniform(1e-4, 0.05), rng.uniform(-1, 1)
        ours, theirs = rk4(f, y, h, u), rk4_step(f, y, h, u)
        assert [v.hex() for v in ours] == [v.hex() for v in theirs]


@pytest.mark.parametrize("model", [Model.QUADROTOR, Model.RIGID_BODY])
def test_the_plant_advances_as_with_rk4_step(model: Model) -> None:
    plant = Plant(VEHICLE, model=model, init_euler_deg=(20.0, -10.0, 5.0),
                  init_rates_deg_s=(30.0, -20.0, 10.0))
    y = list(plant.state)
    f = plant._dyn.derivative if plant.quadrotor else plant._body.derivative
    command = (900.0, 950.0, 870.0, 910.0) if plant.quadrotor else (0.01, -0.02, 0.005)
    for _ in range(50):
        plant.advance(command)
        args = (command, ZERO3, ZERO3) if plant.quadrotor else (command,)
        y = rk4_step(f, y, plant._h, *args)
        inv = (y[plant._q_start] ** 2 + y[plant._q_start + 1] ** 2
               + y[plant._q_start + 2] ** 2 + y[plant._q_start + 3] ** 2) ** -0.5
        for i in range(plant._q_start, plant._q_start + 4):
            y[i] = y[i] * inv
        assert plant.state == y


@pytest.mark.parametrize("rate_hz", [76.0, 50.0, 30.0, 7.3])
def test_the_barometer_draws_its_noise_in_blocks_the_same_numbers(rate_hz: float) -> None:
    params = dataclasses.replace(BaroParams(), rate_hz=rate_hz, noise_pa=2.5)
    control_hz = VEHICLE.ahrs.rate_hz
    b = Baro(params, np.random.default_rng([5, 1]), control_hz)
    reference = np.random.default_rng([5, 1])  # one scalar draw per sample taken
    taken = 0
    for j in range(700):  # past the first block of draws
        height = 10.0 + 0.01 * j
        got = b.step(height)
        if not due(j, rate_hz, control_hz):
            assert got is None
            continue
        noise = params.noise_pa * float(reference.standard_normal())
        assert got == measure(params, height, j / control_hz, noise)
        taken += 1
    assert taken > 60


def test_the_barometer_steps_from_any_period_count() -> None:
    params = dataclasses.replace(BaroParams(), rate_hz=30.0)
    b = Baro(params, np.random.default_rng(0), 76.0)
    for start in (0, 5, 6, 40):
        b.periods = start  # set from outside: the next step still follows due()
        for j in range(start, start + 12):
            assert (b.step(1.0) is not None) == due(j, 30.0, 76.0)


def sim_reset() -> Any:
    msg = mavlink.MAVLink_command_long_message(1, SIM_COMPONENT_ID, mavlink.MAV_CMD_BA_SIM_RESET,
                                               0, *([math.nan] * 7))
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)  # the autopilot
    return msg


@pytest.mark.parametrize("rate_hz", [50.0, 30.0, 7.3])
def test_the_core_s_barometer_is_due_and_measure_across_a_reset(rate_hz: float) -> None:
    """Each HIL_SENSOR is ``measure`` of the height with the stream's next draw, when due."""
    baro = dataclasses.replace(VEHICLE.baro, rate_hz=rate_hz, noise_pa=2.5)
    core = SimCore(dataclasses.replace(VEHICLE, baro=baro), ServeConfig(seed=4, hold=False))
    control_hz = VEHICLE.ahrs.rate_hz
    heights = set()

    def run(n: int) -> int:  # n periods from a fresh barometer: its samples checked
        reference = np.random.default_rng([4, 1])  # the stream restarts at a reset
        taken = 0
        for j in range(n):
            height = -core.plant.position_m[2]
            heights.add(height)
            sensor = core.sensor()
            if due(j, rate_hz, control_hz):
                s = measure(baro, height, j / control_hz,
                            2.5 * float(reference.standard_normal()))
                assert sensor is not None and (sensor.abs_pressure, sensor.pressure_alt,
                                               sensor.temperature) \
                    == (s.pressure_pa / 100.0, s.pressure_alt_m, s.temperature_c)
                taken += 1
            else:
                assert sensor is None
            core.step()
        return taken

    taken = run(80)
    core.command_long(sim_reset())
    taken_after = run(80)
    assert taken == taken_after == sum(due(j, rate_hz, control_hz) for j in range(80))
    assert len(heights) > 40  # the vehicle fell: the heights changed


def test_the_state_fields_written_out_are_those_of_clamp_int() -> None:
    rng = random.Random(7)
    specials = [math.nan, math.inf, -math.inf, 0.0, -0.0, 327.67, 327.675, -327.685, 655.35,
                655.355, 1e12, -1e12]

    def value() -> float:
        return rng.choice(specials) if rng.random() < 0.3 else rng.uniform(-500.0, 500.0)

    for _ in range(3000):
        pos, vel, acc = [tuple(value() for _ in range(3)) for _ in range(3)]
        got = hil_state_quaternion_fields(t_us=123, q=(1.0, 0.0, 0.0, 0.0),
                                          omega_rad_s=(0.1, 0.2, 0.3), position_m=pos,
                                          velocity_m_s=vel, specific_force_m_s2=acc)
        lat, lon = ned_to_geodetic(pos[0], pos[1])
        g = hil_messages.STANDARD_GRAVITY_M_S2
        speed = _int(100.0 * math.hypot(vel[0], vel[1]), _UINT16)
        expected = (_int(lat * 1e7, _INT32), _int(lon * 1e7, _INT32),
                    _int(hil_messages.HOME_ALT_MM - 1000.0 * pos[2], _INT32),
                    *(_int(100.0 * v, _INT16) for v in vel), speed, speed,
                    *(_int(a * 1000.0 / g, _INT16) for a in acc))
        assert got[5:] == expected


def test_the_ahrs_float32_rounding_is_that_of_array_f() -> None:
    """Bit for bit: the float32 sample is ``array("f")`` of the same AHRS's float64 one."""
    assert VEHICLE.ahrs.float32
    ahrs = Ahrs(VEHICLE.ahrs, np.random.default_rng(3))
    twin = Ahrs(dataclasses.replace(VEHICLE.ahrs, float32=False), np.random.default_rng(3))
    rng = random.Random(3)
    for _ in range(500):
        q = [rng.uniform(-1, 1) for _ in range(4)]
        w = [rng.choice([rng.uniform(-40, 40), 1e300, math.nan]) for _ in range(3)]
        s, wide = ahrs.measure(q, w), twin.measure(q, w)
        assert all(isinstance(v, float) for v in (*s.q, *s.omega_rad_s))
        values = (*s.q, *s.omega_rad_s)
        expected = array("f", (*wide.q, *wide.omega_rad_s)).tolist()
        assert [v.hex() for v in values] == [v.hex() for v in expected]


@fast_only
def test_one_call_frames_a_write_as_encode_of_each() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1, hold=False))
    msgs = [*mavlink_statustexts(), *core.rotor_wire(), *core.wire()]
    ours, theirs = make_codec(1, 51), make_codec(1, 51)
    ours.seq = theirs.seq = 250  # across the wrap
    assert fastcodec.frame_all(ours, msgs) == b"".join(encode_frame(theirs, m) for m in msgs)
    assert ours.seq == theirs.seq
    signed, reference = make_codec(1, 51), make_codec(1, 51)
    for c in (signed, reference):
        c.signing.secret_key = bytes(range(32))
        c.signing.sign_outgoing = True
        c.signing.timestamp = 1000
    assert fastcodec.frame_all(signed, msgs) == b"".join(
        fastcodec.encode(reference, m) for m in msgs)


def mavlink_statustexts() -> list[Any]:
    return [mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"sim: lift-off")]


def random_name(rng: random.Random) -> bytes:
    return bytes(rng.choice([0, 65, 90, 95, 49, 127, 200]) for _ in range(rng.randint(0, 10)))


@fast_only
def test_text_types_decode_here_as_pymavlink_decodes_them() -> None:
    rng = random.Random(11)
    for i in range(400):
        if i % 2:
            msg = mavlink.MAVLink_named_value_float_message(
                rng.randint(0, 2**32 - 1), random_name(rng), rng.uniform(-1e4, 1e4))
        else:
            msg = mavlink.MAVLink_debug_vect_message(
                random_name(rng), rng.randint(0, 2**64 - 1), rng.random(), -rng.random(), 0.0)
        frame = bytes(msg.pack(make_codec(3, 4)))
        theirs = make_codec(9, 9).decode(bytearray(frame))
        ours = decode(frame)
        assert ours is not None and isinstance(ours, type(theirs))
        for name, value in vars(theirs).items():
            got = getattr(ours, name)
            assert (got.__dict__ if name == "_header" else got) == \
                (value.__dict__ if name == "_header" else value), name
        assert ours.to_dict() == theirs.to_dict()
        # packed again (as the autopilot forwards the simulator's): pymavlink's frame
        again = fastcodec.text_payload_of(ours)
        assert again is not None
        assert encode_frame(make_codec(1, 1), again) == bytes(theirs.pack(make_codec(1, 1)))
    assert fastcodec.text_payload_of(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)) \
        is None


@fast_only
def test_a_stream_with_the_rotor_report_first_is_decoded_in_place() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1, hold=False))
    core.plant.k = 0
    data = fastcodec.frame_all(make_codec(1, 51), [*core.rotor_wire(), *core.wire()])
    ours = fastcodec.StreamParser(make_codec(1, 1)).parse(data)
    theirs = make_codec(1, 1).parse_buffer(data)
    assert [m.get_type() for m in ours] == [m.get_type() for m in theirs]
    assert [m.to_dict() for m in ours] == [m.to_dict() for m in theirs]
    assert [m.get_type() for m in ours[:4]] == ["NAMED_VALUE_FLOAT"] * 4


class Kept(BatchedLink):
    """A batch link that keeps what it sends."""

    def __init__(self) -> None:
        super().__init__("kept", 1, 1)
        self.batches: list[list[bytes]] = []

    def send_batch(self, frames: list[bytes]) -> None:
        self.batches.append(frames)


def test_a_batch_link_flushes_on_each_running_loop() -> None:
    link = Kept()

    async def one_callback() -> None:
        n = len(link.batches)
        link.send_bytes(b"a")
        link.send_bytes(b"b")
        assert len(link.batches) == n  # not yet: after this callback
        await asyncio.sleep(0)
        assert link.batches[n:] == [[b"a", b"b"]]

    for _ in range(2):  # a second loop: the batch is queued on it, not on the closed one
        asyncio.run(one_callback())
    assert len(link.batches) == 2
    with pytest.raises(RuntimeError):  # no running loop: as asyncio.get_running_loop()
        link.send_bytes(b"c")
