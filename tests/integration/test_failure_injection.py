"""Failure injection over MAVLink (MAV_CMD_INJECT_FAILURE) on a lockstep stack.

One :class:`live_stack.LiveStack` (``sitl serve --lockstep`` and the autopilot as
processes, 10 m start) for the module; every test starts from a ``MAV_CMD_BA_SIM_RESET``
to the start (which also clears the simulator's failures).  The ground station
(:class:`Station`) is a UDP socket with our dialect's codec: it asks for the ground truth
every loop (to know the simulated time), keeps every message and the texts, and judges the
flight on the truth, the rotor speeds the simulator reports (NAMED_VALUE_FLOAT
``ROT1_RAD_S`` ..) and the autopilot's flight log.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from typing import Any

import pytest
from live_stack import LiveStack
from lockstep_station import LockstepStation, lockstep_stack

from mavlink_dialect import mavlink as _M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fields import text_of

pytestmark = pytest.mark.timeout(150)

INJECT = _M.MAV_CMD_INJECT_FAILURE
RESET = _M.MAV_CMD_BA_SIM_RESET
MOTOR, GYRO, BARO = (_M.FAILURE_UNIT_SYSTEM_MOTOR, _M.FAILURE_UNIT_SENSOR_GYRO,
                     _M.FAILURE_UNIT_SENSOR_BARO)
OFF, OK = _M.FAILURE_TYPE_OFF, _M.FAILURE_TYPE_OK
STABILIZED, ALTCTL = 7, 2


def note(key: str, value: Any) -> None:
    """A measured figure (``-s`` shows them)."""
    print(f"[figure] {key} = {value}", file=sys.stderr)


class Station(LockstepStation):
    """The lockstep station (:mod:`lockstep_station`), arming and reading rotor speeds."""

    def take_off(self, main_mode: int) -> int:
        """Mode (DO_SET_MODE), arm; the simulated time of the arming ACK."""
        ack = self.command(_M.MAV_CMD_DO_SET_MODE, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           main_mode)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        ack = self.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        return self.t_us

    def rotors(self, since_us: int) -> list[tuple[int, str, float]]:
        return [(t, text_of(m.name), m.value) for t, m in self.heard
                if t >= since_us and m.get_type() == "NAMED_VALUE_FLOAT"
                and text_of(m.name).startswith("ROT")]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Station]]:
    yield from lockstep_stack(tmp_path_factory.mktemp("failure_log"), Station)


@pytest.fixture
def vehicle(stack: tuple[LiveStack, Station]) -> Iterator[tuple[LiveStack, Station]]:
    """The stack as at its start (an all-NaN reset), failure injection enabled."""
    live, station = stack
    ack = station.command(RESET, *[math.nan] * 7)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, station.texts[-3:]
    station.set_int_param("SYS_FAILURE_EN", 1)
    yield live, station


def test_refused_while_sys_failure_en_is_0(stack: tuple[LiveStack, Station]) -> None:
    _, station = stack
    station.set_int_param("SYS_FAILURE_EN", 0)
    t0 = station.t_us
    ack = station.command(INJECT, MOTOR, OFF, 1)
    assert ack.result == _M.MAV_RESULT_DENIED
    station.text_after(t0, "failure injection disabled (SYS_FAILURE_EN 0)")


def test_motor_1_off_in_flight_stops_rotor_1_and_the_log_shows_it(
        vehicle: tuple[LiveStack, Station]) -> None:
    live, station = vehicle
    t_armed = station.take_off(STABILIZED)
    station.sleep_sim(1.0)
    before = [v for _, name, v in station.rotors(t_armed + 500_000) if name == "ROT1_RAD_S"]
    assert before and min(before) > 100.0  # spinning
    start = len(station.heard)
    ack = station.command(INJECT, MOTOR, OFF, 1)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, station.texts[-3:]
    assert (ack.target_system, ack.target_component) == (255, 190)
    t_ack = station.heard[start:][-1][0]
    station.text_after(t_ack - 100_000, "sim: failure injected: motor 1 off")
    station.sleep_sim(1.0)
    after = station.rotors(t_ack + 500_000)  # the motor lag is 30 ms
    rot1 = [v for _, name, v in after if name == "ROT1_RAD_S"]
    others = [v for _, name, v in after if name in ("ROT2_RAD_S", "ROT4_RAD_S")]
    assert rot1 and max(rot1) < 1.0, rot1[:5]
    stopped = next(t for t, name, v in station.rotors(t_ack) if name == "ROT1_RAD_S" and v < 1.0)
    note("rotor 1 below 1 rad/s after the ACK (simulated s)", (stopped - t_ack) / 1e6)
    assert others and min(others) > 50.0
    # the autopilot keeps commanding rotor 1 (it cannot know), its law within its bounds
    outputs = [m.actuator[0] for t, m in station.heard[start:]
               if m.get_type() == "ACTUATOR_OUTPUT_STATUS" and t > t_ack]
    assert outputs and max(outputs) > 0.1
    log = live.log()
    longs = [r.msg for r in log if r.msg.get_type() == "COMMAND_LONG" and r.msg.command == INJECT]
    assert len(longs) >= 2  # from the station, and forwarded to the simulator
    assert any(m.target_component == SIM_COMPONENT_ID for m in longs)
    log_acks = [r.msg for r in log if r.msg.get_type() == "COMMAND_ACK"
                and r.msg.command == INJECT and r.msg.result == _M.MAV_RESULT_ACCEPTED]
    assert {m.get_srcComponent() for m in log_acks} >= {SIM_COMPONENT_ID, 1}
    assert any(text_of(r.msg.text).startswith("sim: failure injected: motor 1 off")
               for r in log if r.msg.get_type() == "STATUSTEXT")
    logged_rot1 = [r.msg.value for r in log if r.msg.get_type() == "NAMED_VALUE_FLOAT"
                   and text_of(r.msg.name) == "ROT1_RAD_S"]
    assert logged_rot1 and logged_rot1[-1] < 1.0 and max(logged_rot1) > 100.0
    # the law's torque stayed within ATT_GMAX_* through the failure
    bounds = [station.get_param(f"ATT_GMAX_{a}") for a in "XYZ"]
    statuses = [r.msg for r in log if r.msg.get_type() == "BA_CONTROLLER_STATUS"]
    assert len(statuses) > 100
    for s in statuses:
        assert all(abs(g) <= b * (1 + 1e-6) for g, b in zip(s.gamma_nm, bounds, strict=True))


def test_ahrs_off_trips_the_watchdog_and_ok_brings_it_back(
        vehicle: tuple[LiveStack, Station]) -> None:
    live, station = vehicle
    station.take_off(STABILIZED)
    station.sleep_sim(0.5)
    t0 = station.t_us
    ack = station.command(INJECT, GYRO, OFF, 0)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    t_trip = station.text_after(t0, "AHRS: no sample for 3 periods: motors stopped")
    start = len(station.heard)
    hb = station.find("HEARTBEAT", start, lambda m: m.get_srcComponent() == 1)[1]
    assert hb.system_status == _M.MAV_STATE_CRITICAL
    ack = station.command(INJECT, GYRO, OK, 0)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    station.text_after(t_trip, "AHRS: samples resumed")
    # in the flight log: the simulator's time when the autopilot said it (the station hears
    # no truth while no step runs)
    sim_us, t_acked, t_said = 0, None, None
    for r in live.log():
        kind = r.msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            sim_us = r.msg.time_usec
        elif kind == "COMMAND_ACK" and r.msg.command == INJECT and r.msg.get_srcComponent() \
                == SIM_COMPONENT_ID and t_said is None:
            t_acked = sim_us  # the last one before the text: the AHRS OFF
        elif kind == "STATUSTEXT" and text_of(r.msg.text).startswith("AHRS: no sample") \
                and t_said is None:
            t_said = sim_us
    assert t_acked is not None and t_said is not None
    note("AHRS off: the watchdog's text after the simulator's ACK (simulated s)",
         (t_said - t_acked) / 1e6)
    assert 3 * 13_157 <= t_said - t_acked <= 0.5e6


def test_baro_off_makes_altctl_fall_back_to_stabilized(
        vehicle: tuple[LiveStack, Station]) -> None:
    _, station = vehicle
    station.take_off(ALTCTL)
    station.sleep_sim(1.0)
    t0 = station.t_us
    ack = station.command(INJECT, BARO, OFF, 1)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    t_lost = station.text_after(t0, "height estimate lost (no barometer data): STABILIZED")
    note("baro off: ALTCTL -> STABILIZED after (simulated s)", (t_lost - t0) / 1e6)
    assert t_lost - t0 <= 1_200_000  # the estimate's 1 s timeout, and a sample's period
    start = len(station.heard)
    hb = station.find("HEARTBEAT", start, lambda m: m.get_srcComponent() == 1)[1]
    assert (hb.custom_mode >> 16) & 0xFF == STABILIZED


def test_unsupported_failures_are_refused_by_the_simulator(
        vehicle: tuple[LiveStack, Station]) -> None:
    _, station = vehicle
    t0 = station.t_us
    ack = station.command(INJECT, _M.FAILURE_UNIT_SENSOR_GPS, OFF, 0)
    assert ack.result == _M.MAV_RESULT_UNSUPPORTED
    station.text_after(t0, "sim: failure rejected: no gps on this vehicle")


def test_garbage_ahrs_keeps_the_torque_within_its_bounds(
        vehicle: tuple[LiveStack, Station]) -> None:
    """Random attitudes and rates (not detectable with one AHRS): the law stays bounded."""
    live, station = vehicle
    station.take_off(STABILIZED)
    station.sleep_sim(0.3)
    ack = station.command(INJECT, GYRO, _M.FAILURE_TYPE_GARBAGE, 1)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    station.sleep_sim(1.0)
    assert station.command(INJECT, GYRO, OK, 1).result == _M.MAV_RESULT_ACCEPTED
    bounds = [station.get_param(f"ATT_GMAX_{a}") for a in "XYZ"]
    log = live.log()
    i = max(k for k, r in enumerate(log) if r.msg.get_type() == "STATUSTEXT"
            and text_of(r.msg.text).startswith("sim: failure injected: AHRS garbage"))
    statuses = [r.msg for r in log[i:] if r.msg.get_type() == "BA_CONTROLLER_STATUS"]
    assert len(statuses) > 50
    saturated = sum(1 for s in statuses if s.saturated)
    note("garbage AHRS: saturated steps of the law", f"{saturated} of {len(statuses)}")
    assert saturated > 0  # the garbage did reach the law
    for s in statuses:
        assert all(abs(g) <= b * (1 + 1e-6) for g, b in zip(s.gamma_nm, bounds, strict=True))
