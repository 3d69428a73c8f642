"""Failure injection in the simulator (:mod:`sitl.failures`) and in :class:`SimCore`."""

from __future__ import annotations

import math
from typing import Any

import pytest

from airframe.vehicle import load_vehicle
from autopilot import atmosphere
from autopilot import quaternion as quat
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fields import text_of
from mavlink_dialect.links import encode_frame, make_codec
from sitl.ahrs import AhrsSample
from sitl.baro import BaroSample
from sitl.failures import (
    GARBAGE_PRESSURE_PA,
    SLOW_SPEED_FRACTION,
    WRONG_HEIGHT_M,
    WRONG_ROLL_DEG,
    Failures,
    Refusal,
    Request,
    parse_request,
)
from sitl.hil_messages import ROTOR_NAMES
from sitl.sim_core import ROTOR_REPORT_PERIODS, ServeConfig, SimCore

VEHICLE = load_vehicle()
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
MOTOR, GYRO, BARO = (M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_UNIT_SENSOR_GYRO,
                     M.FAILURE_UNIT_SENSOR_BARO)
OFF, STUCK, SLOW = M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_SLOW
RANGE = (math.radians(300.0),) * 3
LEVEL = AhrsSample((1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.3))
BARO_10M = BaroSample(atmosphere.pressure_pa(498.0), 15.0, 498.0)


def failures(*requests: tuple[int, int, int], seed: int = 3) -> Failures:
    f = Failures(seed, RANGE)
    for r in requests:
        req = parse_request(r)
        assert isinstance(req, Request), req
        f.inject(req)
    return f


@pytest.mark.parametrize(("params", "result", "words"), [
    ((M.FAILURE_UNIT_SENSOR_GPS, OFF, 0), M.MAV_RESULT_UNSUPPORTED, "no gps"),
    ((M.FAILURE_UNIT_SYSTEM_BATTERY, OFF, 0), M.MAV_RESULT_UNSUPPORTED, "no battery"),
    ((MOTOR, M.FAILURE_TYPE_GARBAGE, 1), M.MAV_RESULT_UNSUPPORTED, "motor garbage"),
    ((BARO, SLOW, 1), M.MAV_RESULT_UNSUPPORTED, "baro slow"),
    ((GYRO, M.FAILURE_TYPE_DELAYED, 1), M.MAV_RESULT_UNSUPPORTED, "AHRS delayed"),
    ((MOTOR, OFF, 5), M.MAV_RESULT_DENIED, "1..4"),
    ((BARO, OFF, 2), M.MAV_RESULT_DENIED, "1..1"),
    ((MOTOR, 99, 1), M.MAV_RESULT_DENIED, "unknown failure type 99"),
    ((math.nan, OFF, 1), M.MAV_RESULT_DENIED, "integers"),
    ((MOTOR, OFF, 1.5), M.MAV_RESULT_DENIED, "integers"),
    ((MOTOR, OFF, math.inf), M.MAV_RESULT_DENIED, "integers"),
])
def test_requests_it_cannot_carry_out_are_refused_with_a_reason(
        params: tuple[float, float, float], result: int, words: str) -> None:
    r = parse_request(params)
    assert isinstance(r, Refusal) and r.result == result and words in r.reason


def test_accel_and_mag_name_the_one_ahrs_unit() -> None:
    for unit in (M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_UNIT_SENSOR_ACCEL,
                 M.FAILURE_UNIT_SENSOR_MAG):
        assert parse_request((unit, OFF, 0)) == Request("AHRS", OFF, (1,))
    assert parse_request((MOTOR, OFF, 0)).instances == (1, 2, 3, 4)  # type: ignore[union-attr]


def test_motor_off_stuck_slow_and_ok() -> None:
    f = failures((MOTOR, OFF, 1), (MOTOR, STUCK, 2), (MOTOR, SLOW, 3))
    assert f.motors((0.6, 0.7, 0.8, 0.9)) == (0.0, 0.7, SLOW_SPEED_FRACTION * 0.8, 0.9)
    # stuck at the command of the first period after the injection, whatever comes next
    assert f.motors((1.0, 0.1, 0.4, 0.2)) == (0.0, 0.7, SLOW_SPEED_FRACTION * 0.4, 0.2)
    assert f.motors((0.0, 0.0, 0.0, 0.0))[1] == 0.7  # a stuck ESC ignores the disarm too
    f.inject(parse_request((MOTOR, M.FAILURE_TYPE_OK, 0)))  # type: ignore[arg-type]
    assert f.motors((0.6, 0.7, 0.8, 0.9)) == (0.6, 0.7, 0.8, 0.9) and f.active == {}


def test_all_motors_off_with_instance_0() -> None:
    assert failures((MOTOR, OFF, 0)).motors((0.5,) * 4) == (0.0,) * 4


def test_ahrs_off_stuck_wrong() -> None:
    f = failures()
    assert f.ahrs(LEVEL) == LEVEL
    f.inject(Request("AHRS", STUCK, (1,)))
    other = AhrsSample((0.0, 1.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert f.ahrs(other) == LEVEL and f.ahrs(other) == LEVEL  # the last one before
    f.inject(Request("AHRS", OFF, (1,)))
    assert f.ahrs(LEVEL) is None
    f.inject(Request("AHRS", M.FAILURE_TYPE_WRONG, (1,)))
    q = quat.from_euler_deg((0.0, 20.0, 30.0))
    wrong = f.ahrs(AhrsSample(q, (0.1, 0.2, 0.3)))
    assert wrong is not None and wrong.omega_rad_s == (0.1, 0.2, 0.3)
    roll, pitch, yaw = (math.degrees(a) for a in quat.euler_zyx(wrong.q))
    assert (roll, pitch, yaw) == pytest.approx((WRONG_ROLL_DEG, 20.0, 30.0), abs=1e-9)
    f.inject(Request("AHRS", M.FAILURE_TYPE_OK, (1,)))
    assert f.ahrs(LEVEL) == LEVEL


def test_ahrs_garbage_is_random_bounded_and_seeded() -> None:
    a = failures((GYRO, M.FAILURE_TYPE_GARBAGE, 1))
    b = failures((GYRO, M.FAILURE_TYPE_GARBAGE, 1))
    first = [a.ahrs(LEVEL) for _ in range(50)]
    assert first == [b.ahrs(LEVEL) for _ in range(50)]
    assert len(set(first)) == 50
    for s in first:
        assert s is not None and math.fsum(v * v for v in s.q) == pytest.approx(1.0)
        assert all(abs(w) <= r for w, r in zip(s.omega_rad_s, RANGE, strict=True))
    c = failures((GYRO, M.FAILURE_TYPE_GARBAGE, 1), seed=4)
    assert [c.ahrs(LEVEL) for _ in range(50)] != first


def test_intermittent_drops_about_half_seeded() -> None:
    f = failures((GYRO, M.FAILURE_TYPE_INTERMITTENT, 1), (BARO, M.FAILURE_TYPE_INTERMITTENT, 1))
    kept = [f.ahrs(LEVEL) is not None for _ in range(2000)]
    assert 900 < sum(kept) < 1100 and not all(kept[:10]) and any(kept[:10])
    g = failures((GYRO, M.FAILURE_TYPE_INTERMITTENT, 1), (BARO, M.FAILURE_TYPE_INTERMITTENT, 1))
    assert [g.ahrs(LEVEL) is not None for _ in range(2000)] == kept
    assert 900 < sum(f.baro(BARO_10M) is not None for _ in range(2000)) < 1100


def test_baro_off_stuck_wrong_garbage() -> None:
    f = failures()
    assert f.baro(BARO_10M) == BARO_10M and f.baro(None) is None
    f.inject(Request("baro", STUCK, (1,)))
    assert f.baro(BaroSample(90_000.0, 15.0, 1000.0)) == BARO_10M
    f.inject(Request("baro", OFF, (1,)))
    assert f.baro(BARO_10M) is None
    f.inject(Request("baro", M.FAILURE_TYPE_WRONG, (1,)))
    w = f.baro(BARO_10M)
    assert w is not None
    assert atmosphere.altitude_m(w.pressure_pa) == pytest.approx(498.0 + WRONG_HEIGHT_M)
    assert w.pressure_alt_m == pytest.approx(498.0 + WRONG_HEIGHT_M)
    f.inject(Request("baro", M.FAILURE_TYPE_GARBAGE, (1,)))
    g = [f.baro(BARO_10M) for _ in range(100)]
    lo, hi = GARBAGE_PRESSURE_PA
    assert all(s is not None and lo <= s.pressure_pa <= hi for s in g)
    assert len({s.pressure_pa for s in g if s is not None}) == 100


def test_command_text_and_result() -> None:
    f = Failures(0, RANGE)
    assert f.command((MOTOR, OFF, 1)) == (M.MAV_RESULT_ACCEPTED,
                                          "sim: failure injected: motor 1 off")
    assert f.command((MOTOR, M.FAILURE_TYPE_OK, 1)) == (M.MAV_RESULT_ACCEPTED,
                                                        "sim: failure cleared: motor 1")
    assert f.command((BARO, STUCK, 0)) == (M.MAV_RESULT_ACCEPTED,
                                           "sim: failure injected: baro stuck")
    assert f.command((M.FAILURE_UNIT_SENSOR_GPS, OFF, 0)) == (
        M.MAV_RESULT_UNSUPPORTED, "sim: failure rejected: no gps on this vehicle")


# ------------------------------------------------------------------ in the simulator core
def inject_msg(unit: int, kind: int, instance: int) -> Any:
    msg = M.MAVLink_command_long_message(1, SIM_COMPONENT_ID, M.MAV_CMD_INJECT_FAILURE, 0,
                                         unit, kind, instance, 0, 0, 0, 0)
    msg._header = M.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)  # the autopilot
    return msg


def hover(core: SimCore, n: int) -> list[tuple[Any, ...]]:
    """``n`` periods at the hover command, armed; the wire of each period, as received."""
    u = VEHICLE.geometry.hover_speed_rad_s(VEHICLE.hover_thrust_n) \
        / VEHICLE.geometry.max_speed_rad_s
    codec, receiver = make_codec(1, SIM_COMPONENT_ID), make_codec(255, 0)
    sent = []
    for _ in range(n):
        data = b"".join(encode_frame(codec, m) for m in (*core.rotor_wire(), *core.wire()))
        sent.append(tuple(receiver.parse_buffer(data) or ()))
        core.actuator(M.MAVLink_hil_actuator_controls_message(
            core.plant.t_us, [u] * 4 + [0.0] * 12, ARMED, 1), lockstep=True)
        core.step()
    return sent


def kinds(wire: tuple[Any, ...]) -> list[str]:
    return [m.get_type() for m in wire]


def test_simcore_motor_1_off_stops_rotor_1_and_reports_it() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1))
    hover(core, 20)
    hover_speed = core.rotor_speeds_rad_s[0]
    assert hover_speed > 100.0
    answer = core.command_long(inject_msg(MOTOR, OFF, 1))
    assert answer[0].get_type() == "COMMAND_ACK" and answer[0].result == M.MAV_RESULT_ACCEPTED
    assert (answer[0].target_system, answer[0].target_component) == (1, 1)
    assert text_of(answer[1].text) == "sim: failure injected: motor 1 off"
    assert answer[1].severity == M.MAV_SEVERITY_WARNING
    wires = hover(core, 76)  # one second: the rotor spins down with the motor lag
    w = core.rotor_speeds_rad_s
    assert w[0] < 1.0 and min(w[1:]) > 0.9 * hover_speed
    reports = [m for wire in wires for m in wire if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert len(reports) % 4 == 0 and len(reports) // 4 in (76 // ROTOR_REPORT_PERIODS,
                                                          76 // ROTOR_REPORT_PERIODS + 1)
    assert [text_of(m.name) for m in reports[:4]] == list(ROTOR_NAMES)
    assert reports[-4].value < 1.0 and reports[-3].value > 0.9 * hover_speed
    core.command_long(inject_msg(MOTOR, M.FAILURE_TYPE_OK, 1))
    hover(core, 76)
    assert core.rotor_speeds_rad_s[0] > 0.9 * hover_speed


def test_simcore_ahrs_off_sends_the_truth_but_no_sample() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1))
    hover(core, 3)
    core.command_long(inject_msg(GYRO, OFF, 0))
    assert core.awaits_answer  # the sample already sent still awaits its answer
    hover(core, 1)
    assert "ATTITUDE_QUATERNION" not in kinds(core.messages()) and not core.awaits_answer
    assert "HIL_STATE_QUATERNION" in kinds(core.messages())
    core.step()  # no command comes: the period runs on the last one
    core.command_long(inject_msg(GYRO, M.FAILURE_TYPE_OK, 0))
    core.step()
    assert kinds(core.messages())[-1] == "ATTITUDE_QUATERNION" and core.awaits_answer


def test_simcore_baro_off_stops_hil_sensor_and_a_reset_clears_failures() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1))
    assert "HIL_SENSOR" in kinds(core.messages())
    core.command_long(inject_msg(BARO, OFF, 1))
    core.command_long(inject_msg(MOTOR, OFF, 0))
    hover(core, 20)
    assert not any("HIL_SENSOR" in kinds(w) for w in hover(core, 20))
    reset = M.MAVLink_command_long_message(1, SIM_COMPONENT_ID, M.MAV_CMD_BA_SIM_RESET, 0,
                                           *[math.nan] * 7)
    reset._header = M.MAVLink_header(reset.id, srcSystem=1, srcComponent=1)
    core.command_long(reset)
    assert core.failures.active == {} and "HIL_SENSOR" in kinds(core.messages())


def test_simcore_refusal_is_acked_with_its_result_and_reason() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=1))
    ack, *texts = core.command_long(inject_msg(M.FAILURE_UNIT_SENSOR_GPS, OFF, 0))
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert "".join(text_of(t.text) for t in texts) == \
        "sim: failure rejected: no gps on this vehicle"


def test_a_flight_without_failures_is_unchanged_by_a_cleared_one() -> None:
    plain = SimCore(VEHICLE, ServeConfig(seed=5))
    cleared = SimCore(VEHICLE, ServeConfig(seed=5))
    cleared.command_long(inject_msg(BARO, M.FAILURE_TYPE_OK, 0))
    cleared.command_long(inject_msg(MOTOR, M.FAILURE_TYPE_OK, 0))
    a, b = hover(plain, 60), hover(cleared, 60)
    assert [[m.get_msgbuf() for m in w] for w in a] == [[m.get_msgbuf() for m in w] for w in b]
