"""ESC_STATUS and ESC_INFO on a lockstep stack: the simulator's rotor speeds as PX4 streams them.

One :class:`live_stack.LiveStack` (``sitl serve --lockstep`` and the autopilot as processes)
for the module; the ground station is the lockstep station (:mod:`lockstep_station`, our
dialect's codec) on the GCS link, which also hears the simulator's rotor speeds the
autopilot forwards (NAMED_VALUE_FLOAT ``ROT1_RAD_S`` .. ``ROT4_RAD_S``).  Windows are
simulated time; the rates are counted on it.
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
from mavlink_dialect.fields import text_of

pytestmark = pytest.mark.timeout(150)

ROTORS = ("ROT1_RAD_S", "ROT2_RAD_S", "ROT3_RAD_S", "ROT4_RAD_S")
ESC_STATUS = _M.MAVLINK_MSG_ID_ESC_STATUS
STABILIZED = 7


def note(key: str, value: Any) -> None:
    """A measured figure (``-s`` shows them)."""
    print(f"[figure] {key} = {value}", file=sys.stderr)


def rpm(omega_rad_s: float) -> int:
    return round(omega_rad_s * 60.0 / (2.0 * math.pi))


class Station(LockstepStation):
    """The lockstep station, arming in STABILIZED."""

    def arm(self) -> int:
        """STABILIZED (DO_SET_MODE) and arm: the rotors spin; the simulated time then."""
        ack = self.command(_M.MAV_CMD_DO_SET_MODE, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           STABILIZED)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        ack = self.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        return self.t_us

    def esc_statuses(self, start: int, end: int | None = None) -> list[Any]:
        """The ESC_STATUS heard between indexes ``start`` and ``end`` of :attr:`heard`."""
        return [m for _, m in self.heard[start:end] if m.get_type() == "ESC_STATUS"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Station]]:
    yield from lockstep_stack(tmp_path_factory.mktemp("esc_log"), Station)


@pytest.fixture
def station(stack: tuple[LiveStack, Station]) -> Iterator[Station]:
    """The stack as at its start (an all-NaN reset), the default ESC_STATUS rate."""
    _, st = stack
    ack = st.command(_M.MAV_CMD_BA_SIM_RESET, *[math.nan] * 7)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, st.texts[-3:]
    yield st
    ack = st.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, ESC_STATUS, 0)  # default again
    assert ack.result == _M.MAV_RESULT_ACCEPTED


def test_esc_status_rpm_is_the_simulators_rotor_speeds(station: Station) -> None:
    start = len(station.heard)
    station.arm()
    station.sleep_sim(4.0)
    heard = station.heard[start:]
    reports: dict[int, dict[str, float]] = {}  # time_boot_ms -> name -> rad/s
    last_ms: int | None = None
    checked, spinning = 0, 0
    for _, m in heard:
        kind = m.get_type()
        if kind == "NAMED_VALUE_FLOAT" and text_of(m.name) in ROTORS:
            reports.setdefault(m.time_boot_ms, {})[text_of(m.name)] = m.value
            last_ms = m.time_boot_ms
        elif kind == "ESC_STATUS" and last_ms is not None:
            got = reports[last_ms]
            if len(got) < 4:  # a datagram of the last report lost: nothing to compare
                continue
            assert m.index == 0
            assert m.rpm == [rpm(got[name]) for name in ROTORS], (m.rpm, got)
            assert abs(m.time_usec - last_ms * 1000) <= 30_000  # its arrival, one period
            checked += 1
            spinning += min(m.rpm) > 900  # armed: each rotor above ~100 rad/s
    note("esc.checked_statuses", checked)
    assert checked >= 3 and spinning >= 2, (checked, spinning)
    infos = [m for _, m in heard if m.get_type() == "ESC_INFO"]
    assert infos and all(i.count == 4 and i.info == 0b1111 for i in infos)
    assert all(i.connection_type == _M.ESC_CONNECTION_TYPE_PPM for i in infos)
    assert all(i.failure_flags == [0] * 4 for i in infos)
    counters = [i.counter for i in infos]
    assert counters == sorted(counters) and counters[-1] > counters[0]


def test_set_message_interval_changes_the_esc_status_rate(station: Station) -> None:
    station.arm()
    station.sleep_sim(0.5)
    start = len(station.heard)
    station.sleep_sim(3.0)
    default = len(station.esc_statuses(start))
    ack = station.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, ESC_STATUS, 100_000)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    ack = station.command(_M.MAV_CMD_GET_MESSAGE_INTERVAL, ESC_STATUS)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    interval = station.find("MESSAGE_INTERVAL", start, lambda m: m.message_id == ESC_STATUS)
    assert interval[1].interval_us == 100_000
    station.sleep_sim(0.2)
    start = len(station.heard)
    station.sleep_sim(3.0)
    fast = len(station.esc_statuses(start))
    ack = station.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, ESC_STATUS, -1)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    station.sleep_sim(0.2)
    start = len(station.heard)
    station.sleep_sim(2.0)
    off = len(station.esc_statuses(start))
    note("esc.status_per_3s_default_10hz_and_2s_off", (default, fast, off))
    assert 2 <= default <= 5  # PX4's 1 Hz on the GCS link
    assert 26 <= fast <= 33  # 10 Hz
    assert off == 0


def test_request_message_gives_esc_info_and_status(station: Station) -> None:
    station.sleep_sim(0.5)  # rotor reports have come
    start = len(station.heard)
    ack = station.command(_M.MAV_CMD_REQUEST_MESSAGE, _M.MAVLINK_MSG_ID_ESC_INFO)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    _, info = station.find("ESC_INFO", start)
    assert info.count == 4 and info.index == 0 and info.counter > 0
    start = len(station.heard)
    ack = station.command(_M.MAV_CMD_REQUEST_MESSAGE, ESC_STATUS)
    assert ack.result == _M.MAV_RESULT_ACCEPTED
    acked = next(i for i in range(len(station.heard) - 1, start - 1, -1)
                 if station.heard[i][1].get_type() == "COMMAND_ACK")
    _, status = station.find("ESC_STATUS", acked)
    # built when the command came: from the last whole report heard before its ACK
    names: dict[str, tuple[int, float]] = {}
    for _, m in station.heard[:acked]:
        if m.get_type() == "NAMED_VALUE_FLOAT" and text_of(m.name) in ROTORS:
            names[text_of(m.name)] = (m.time_boot_ms, m.value)
    assert len({t for t, _ in names.values()}) == 1, names  # one whole report
    assert status.rpm == [rpm(names[name][1]) for name in ROTORS]
