"""``gcs failure COMPONENT TYPE [-i N]`` (PX4's ``failure`` command) against a lockstep stack.

One :class:`live_stack.LiveStack` (``sitl serve --lockstep --test-stand`` and the autopilot
as processes) for the module: on the test stand the vehicle turns but never falls, so its
rotors keep being commanded however long a failure lasts on a loaded machine.  A
:class:`lockstep_station.LockstepStation` owns the ground-station port and judges the
flight on the simulated time it hears (the rotor speeds the simulator reports,
NAMED_VALUE_FLOAT ``ROT1_RAD_S`` ..); the tool under test runs as ``python -m gcs`` beside
it, through the autopilot's own GCS port (``--connect udpout:``), as QGroundControl and
MAVProxy share a PX4 SITL.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator

import pytest
from live_stack import LiveStack
from lockstep_station import LockstepStation, lockstep_stack
from support import one_line_error, run_module

from autopilot.services.failure_injection import DISABLED_TEXT
from gcs.failure_tool import COMPONENTS, TYPES, command_params, refusal_text
from mavlink_dialect import mavlink as _M
from mavlink_dialect.fields import text_of

pytestmark = pytest.mark.timeout(180)

STABILIZED = 7
SPINNING_RAD_S = 100.0
STOPPED_RAD_S = 1.0
MOTOR_LAG_MARGIN_US = 500_000  # the motor lag is 30 ms


def note(key: str, value: object) -> None:
    """A measured figure (``-s`` shows them)."""
    print(f"[figure] {key} = {value}", file=sys.stderr)


# ----------------------------------------------------------------------------- pure parts
def test_the_names_are_px4s_and_the_values_the_dialects() -> None:
    # src/systemcmds/failure/failure.cpp: failure_units[] and failure_types[], in order
    assert list(COMPONENTS) == [
        "gyro", "accel", "mag", "baro", "gps", "optical_flow", "vio", "distance_sensor",
        "airspeed", "battery", "motor", "servo", "avoidance", "rc_signal", "mavlink_signal"]
    assert list(TYPES) == ["ok", "off", "stuck", "garbage", "wrong", "slow", "delayed",
                           "intermittent"]
    assert command_params("motor", "off", 1) == (
        _M.FAILURE_UNIT_SYSTEM_MOTOR, _M.FAILURE_TYPE_OFF, 1.0)
    assert command_params("baro", "intermittent", 0) == (
        _M.FAILURE_UNIT_SENSOR_BARO, _M.FAILURE_TYPE_INTERMITTENT, 0.0)


@pytest.mark.parametrize(("result", "texts", "expected"), [
    (_M.MAV_RESULT_DENIED, [DISABLED_TEXT],
     "X: failure injection is disabled on the vehicle (SYS_FAILURE_EN 0); enable it with "
     "`gcs param set SYS_FAILURE_EN 1`"),
    (_M.MAV_RESULT_TEMPORARILY_REJECTED, ["armed", "failure injection refused: one is in "
                                          "progress"],
     "X: not now (TEMPORARILY_REJECTED: failure injection refused: one is in progress); "
     "try again"),
    (_M.MAV_RESULT_FAILED, ["failure injection failed: no answer from the simulator in 5 s"],
     "X: refused (FAILED: failure injection failed: no answer from the simulator in 5 s)"),
    (_M.MAV_RESULT_DENIED, [], "X: refused (DENIED)"),
])
def test_a_refusal_is_one_line_with_the_vehicles_reason(result: int, texts: list[str],
                                                        expected: str) -> None:
    assert refusal_text("X", result, texts) == expected


# ----------------------------------------------------------------------------- the stack
class Station(LockstepStation):
    """The lockstep station, reading the rotor speeds the simulator reports."""

    def rotor(self, name: str, since_us: int, until_us: int | None = None) -> list[float]:
        """The speeds (rad/s) of rotor ``name`` (``ROT1_RAD_S``) heard in a window."""
        return [m.value for t, m in list(self.heard)
                if t >= since_us and (until_us is None or t < until_us)
                and m.get_type() == "NAMED_VALUE_FLOAT" and text_of(m.name) == name]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Station]]:
    yield from lockstep_stack(tmp_path_factory.mktemp("failure_tool_log"), Station,
                              sim_args=["--test-stand"])


def gcs(live: LiveStack, *args: str) -> subprocess.CompletedProcess[str]:
    """``python -m gcs ARGS`` beside the station (the autopilot's own GCS port)."""
    return run_module("gcs", *args, "--connect", f"udpout:127.0.0.1:{live.gcs_local_port()}",
                      "--timeout", "20", timeout_s=90)


def accepted(live: LiveStack, station: Station, args: list[str], what: str, text: str) -> int:
    """``gcs failure ARGS`` accepted: exit 0, ``WHAT: ACCEPTED`` first, the simulator's
    ``text`` printed; returns the simulated time (us) the station heard ``text``."""
    t0 = station.t_us
    r = gcs(live, "failure", *args)
    assert r.returncode == 0, (r.stdout, r.stderr)
    out = r.stdout.splitlines()
    assert out[0] == f"{what}: ACCEPTED", r.stdout
    assert f"vehicle: {text}" in out, r.stdout
    return station.text_after(t0, text)


def reset(station: Station) -> None:
    """The vehicle as at its start (disarmed, STABILIZED, the simulator's failures cleared)."""
    ack = station.command(_M.MAV_CMD_BA_SIM_RESET, *[math.nan] * 7)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, station.texts[-3:]


def test_refused_while_sys_failure_en_is_0_says_how_to_enable_it(
        stack: tuple[LiveStack, Station]) -> None:
    live, station = stack
    reset(station)
    station.set_int_param("SYS_FAILURE_EN", 0)
    heard = len(station.texts)
    r = gcs(live, "failure", "motor", "off", "-i", "1")
    assert r.returncode == 1, (r.stdout, r.stderr)
    out = r.stdout.splitlines()
    assert out[0] == "FAILURE motor off -i 1: DENIED", r.stdout
    assert "vehicle: failure injection disabled (SYS_FAILURE_EN 0)" in out, r.stdout
    error = one_line_error(r)
    assert error.startswith("gcs failure: error: FAILURE motor off -i 1: "), error
    assert "`gcs param set SYS_FAILURE_EN 1`" in error, error
    assert not [t for t in station.texts[heard:] if t.startswith("sim: failure")]  # not sent on


def test_motor_off_stops_rotor_1_and_ok_brings_it_back(
        stack: tuple[LiveStack, Station]) -> None:
    live, station = stack
    reset(station)
    enable = gcs(live, "param", "set", "SYS_FAILURE_EN", "1")  # what the refusal says to do
    assert enable.returncode == 0, enable.stderr
    ack = station.command(_M.MAV_CMD_DO_SET_MODE, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          STABILIZED)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, station.texts[-3:]
    ack = station.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, station.texts[-3:]
    t_armed = station.t_us
    station.sleep_sim(1.0)
    spinning = station.rotor("ROT1_RAD_S", t_armed + MOTOR_LAG_MARGIN_US)
    assert spinning and min(spinning) > SPINNING_RAD_S, spinning[:5]

    t_off = accepted(live, station, ["motor", "off", "-i", "1"], "FAILURE motor off -i 1",
                     "sim: failure injected: motor 1 off")
    station.sleep_sim(1.0)
    after = station.rotor("ROT1_RAD_S", t_off + MOTOR_LAG_MARGIN_US)
    assert after and max(after) < STOPPED_RAD_S, after[:5]
    stopped = next(t for t, m in list(station.heard) if t >= t_off
                   and m.get_type() == "NAMED_VALUE_FLOAT" and text_of(m.name) == "ROT1_RAD_S"
                   and m.value < STOPPED_RAD_S)
    note("rotor 1 below 1 rad/s after the simulator's text (simulated s)",
         (stopped - t_off) / 1e6)
    others = station.rotor("ROT3_RAD_S", t_off + MOTOR_LAG_MARGIN_US)
    assert others and max(others) > SPINNING_RAD_S, others[:5]  # only rotor 1 is off

    t_ok = accepted(live, station, ["motor", "ok", "--instance", "1"], "FAILURE motor ok -i 1",
                    "sim: failure cleared: motor 1")
    station.sleep_sim(1.0)
    back = station.rotor("ROT1_RAD_S", t_ok + MOTOR_LAG_MARGIN_US)
    assert back and max(back) > SPINNING_RAD_S, back[:5]
    ack = station.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
    assert ack.result == _M.MAV_RESULT_ACCEPTED


def test_a_component_the_vehicle_lacks_is_refused_with_the_simulators_reason(
        stack: tuple[LiveStack, Station]) -> None:
    live, station = stack
    reset(station)
    station.set_int_param("SYS_FAILURE_EN", 1)
    r = gcs(live, "failure", "gps", "off")
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stdout.splitlines()[0] == "FAILURE gps off -i 0: UNSUPPORTED", r.stdout
    assert one_line_error(r) == ("gcs failure: error: FAILURE gps off -i 0: refused "
                                 "(UNSUPPORTED: sim: failure rejected: no gps on this vehicle)")


@pytest.mark.parametrize(("argv", "names"), [
    (["failure", "rotor", "off"], ("'gyro'", "'baro'", "'motor'", "'mavlink_signal'")),
    (["failure", "motor", "broken"], ("'ok'", "'off'", "'stuck'", "'intermittent'")),
    (["failure", "motor", "off", "-i", "-1"], ("0..255",)),
])
def test_a_bad_name_is_a_usage_error_listing_the_valid_ones(argv: list[str],
                                                           names: tuple[str, ...]) -> None:
    r = run_module("gcs", *argv, "--timeout", "0.1")
    assert r.returncode == 2, (r.stdout, r.stderr)
    error = one_line_error(r)
    assert error.startswith("gcs failure: error: argument "), error
    for name in names:
        assert name in error, (name, error)
