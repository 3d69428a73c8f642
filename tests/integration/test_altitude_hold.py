"""Height hold over MAVLink: a lockstep stack with the simulator's barometer (noise on).

One :class:`live_stack.LiveStack` (``sitl serve --lockstep`` and the autopilot as processes,
the default 10 m start) for the module: ALTCTL with centred sticks holds its height, OFFBOARD
tilted with the thrust-ignore bit holds its height, and the reset (MAV_CMD_BA_SIM_RESET)
answers once, puts the vehicle where it was asked, and is marked in the flight log; every
flight starts from such a reset (all NaN: the start again).  The ground station
(:class:`Gcs`) is a UDP socket with our dialect's codec; it streams its sticks and
setpoints on *simulated* time (the HIL_STATE_QUATERNION it asks for) and judges the flight
on that ground truth.  The loss timeouts are raised (the station is not in the lockstep).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from live_stack import LiveStack
from lockstep_station import LockstepStation

from autopilot import quaternion as quat
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HOME_ALT_MM, SIM_COMPONENT_ID

pytestmark = pytest.mark.timeout(150)

_M = mavlink
RESET = _M.MAV_CMD_BA_SIM_RESET
ALTCTL, OFFBOARD = 2, 6
STREAM_PERIOD_US = 40_000  # sticks and setpoints at 25 Hz of simulated time


class Gcs(LockstepStation):
    """The lockstep station (:mod:`lockstep_station`), streaming sticks and setpoints on
    simulated time and keeping the true height."""

    def __init__(self, port: int) -> None:
        self.truth: list[tuple[int, float, tuple[float, ...]]] = []  # t, height, q
        self.sticks: tuple[int, int, int, int] | None = None
        self.setpoint: tuple[tuple[float, ...], float, int] | None = None
        self._next_us = 0
        super().__init__(port)

    def on_truth(self, msg: Any) -> None:
        """Keep the true height; send the sticks and the setpoint at 25 Hz of sim time."""
        self.truth.append((self.t_us, (msg.alt - HOME_ALT_MM) / 1000.0,
                           tuple(msg.attitude_quaternion)))
        if self.t_us >= self._next_us:
            self._next_us = self.t_us + STREAM_PERIOD_US
            if self.sticks is not None:
                self.send(_M.MAVLink_manual_control_message(1, *self.sticks, 0))
            if self.setpoint is not None:
                q, thrust, mask = self.setpoint
                self.send(_M.MAVLink_set_attitude_target_message(
                    0, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust))

    def take_off(self, main_mode: int) -> int:
        """Mode (SET_MODE, as QGroundControl), arm; the simulated time of the arming ACK."""
        start = len(self.heard)
        self.send(_M.MAVLink_set_mode_message(1, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                              main_mode << 16))
        ack = self.find("COMMAND_ACK", start, lambda m: m.command == _M.MAV_CMD_DO_SET_MODE)
        assert ack[1].result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        ack = self.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, self.texts[-3:])
        return self.t_us

    def heights(self, t0_us: int, t1_us: int) -> np.ndarray:
        return np.array([h for t, h, _ in self.truth if t0_us <= t <= t1_us])


def reset(gcs: Gcs, *params: float) -> tuple[int, Any]:
    """MAV_CMD_BA_SIM_RESET (missing params NaN); its ACK and the time it was heard."""
    start = len(gcs.heard)
    p = [*params, *[math.nan] * 7][:7]
    gcs.send(_M.MAVLink_command_long_message(1, 1, RESET, 0, *p))
    return gcs.find("COMMAND_ACK", start, lambda m: m.command == RESET)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Gcs]]:
    live = LiveStack(tmp_path_factory.mktemp("altitude_log"), lockstep=True)
    gcs: Gcs | None = None
    try:
        gcs = Gcs(live.gcs_port)
        gcs.set_param("COM_RC_LOSS_T", 35.0)
        gcs.set_param("COM_OF_LOSS_T", 60.0)
        yield live, gcs
    finally:
        if gcs is not None:
            gcs.close()
        live.close()


@pytest.fixture
def vehicle(stack: tuple[LiveStack, Gcs]) -> Iterator[tuple[LiveStack, Gcs]]:
    """The stack as at its start: an all-NaN reset (which repeats the start)."""
    live, gcs = stack
    gcs.sticks = gcs.setpoint = None
    _, ack = reset(gcs)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, gcs.texts[-3:])
    yield live, gcs
    gcs.sticks = gcs.setpoint = None


def test_altctl_centred_holds_the_height_for_30_s_with_baro_noise(
        vehicle: tuple[LiveStack, Gcs]) -> None:
    live, gcs = vehicle
    gcs.sticks = (0, 0, 500, 0)
    gcs.sleep_sim(0.3)
    start = len(gcs.texts)
    t0 = gcs.take_off(ALTCTL)
    gcs.sleep_sim(32.5)
    h = gcs.heights(t0 + 2_000_000, t0 + 32_000_000)
    assert len(h) >= 30 * 70
    h0 = gcs.heights(t0 - 100_000, t0 + 20_000)[-1]
    assert np.abs(h - h0).max() <= 0.5, f"{h.min():.2f}..{h.max():.2f} m, started {h0:.2f}"
    assert not [t for t in gcs.texts[start:] if "ground contact" in t]
    # what the autopilot estimated and said (ALTITUDE) follows the truth
    alts = [(t, m) for t, m in gcs.heard if m.get_type() == "ALTITUDE" and t >= t0 + 2e6]
    assert alts
    truth = dict((t, hh) for t, hh, _ in gcs.truth)
    errors = [m.altitude_relative - truth[t] for t, m in alts if t in truth]
    assert errors and max(abs(e) for e in errors) <= 0.3, errors
    # the barometer noise was on
    baro = [r.msg.abs_pressure for r in live.log() if r.msg.get_type() == "HIL_SENSOR"]
    assert len(baro) > 100 and np.std(np.diff(baro)) > 0.0


def test_tilted_offboard_with_thrust_ignore_holds_the_height(
        vehicle: tuple[LiveStack, Gcs]) -> None:
    _, gcs = vehicle
    q15 = tuple(float(c) for c in quat.from_euler_deg((15.0, 0.0, 0.0)))
    gcs.setpoint = (q15, 0.58, 7 | _M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
    gcs.sleep_sim(0.3)
    start = len(gcs.texts)
    t0 = gcs.take_off(OFFBOARD)
    gcs.sleep_sim(20.5)
    h = gcs.heights(t0, t0 + 20_000_000)
    h0 = h[0]
    assert np.abs(h - h0).max() <= 1.0, f"{h.min():.2f}..{h.max():.2f} m from {h0:.2f}"
    assert not [t for t in gcs.texts[start:] if "ground contact" in t]
    tilt = [math.degrees(2 * math.asin(min(1.0, math.hypot(q[1], q[2]))))
            for t, _, q in gcs.truth if t >= t0 + 5_000_000]
    assert abs(np.mean(tilt) - 15.0) < 1.0


def test_reset_acks_once_at_the_new_state_and_is_in_the_flight_log(
        vehicle: tuple[LiveStack, Gcs]) -> None:
    live, gcs = vehicle
    gcs.sticks = (0, 0, 500, 0)
    gcs.take_off(ALTCTL)
    gcs.sleep_sim(1.0)
    start, n_texts = len(gcs.heard), len(gcs.texts)
    t_ack, ack = reset(gcs, -28.0, 13.0, -23.0)
    assert ack.result == _M.MAV_RESULT_ACCEPTED, (ack, gcs.texts[n_texts:])
    assert (ack.target_system, ack.target_component) == (255, 190)
    gcs.sleep_sim(0.5)
    acks = [m for _, m in gcs.heard[start:] if m.get_type() == "COMMAND_ACK"
            and m.command == RESET]
    assert len(acks) == 1, acks  # one final ACK, no IN_PROGRESS
    after = next(q for t, _, q in gcs.truth if t > t_ack)  # the state after the ACK
    wanted = quat.from_euler_deg((-28.0, 13.0, -23.0))
    err = math.degrees(2 * math.acos(min(1.0, abs(float(np.dot(after, wanted))))))
    assert err <= 0.5, f"{err:.3f} deg from the reset attitude"
    hb = gcs.find("HEARTBEAT", len(gcs.heard), lambda m: m.get_srcComponent() == 1)[1]
    assert not hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 7  # STABILIZED
    assert [t for t in gcs.texts[n_texts:] if re.match(r"reset: ", t)]
    log = [r.msg for r in live.log()]
    forwarded = [m for m in log if m.get_type() == "COMMAND_LONG" and m.command == RESET
                 and m.target_component == SIM_COMPONENT_ID]
    sim_acks = [m for m in log if m.get_type() == "COMMAND_ACK" and m.command == RESET
                and m.get_srcComponent() == SIM_COMPONENT_ID]
    gcs_acks = [m for m in log if m.get_type() == "COMMAND_ACK" and m.command == RESET
                and m.get_srcComponent() == 1]
    assert forwarded and sim_acks and gcs_acks
    assert forwarded[-1].param1 == -28.0 and math.isnan(forwarded[-1].param7)


def test_reset_refusals(vehicle: tuple[LiveStack, Gcs]) -> None:
    _, gcs = vehicle
    n = len(gcs.texts)
    _, ack = reset(gcs, math.inf, 0.0, 0.0)
    assert ack.result == _M.MAV_RESULT_DENIED
    gcs.wait(lambda: [t for t in gcs.texts[n:] if "reset refused" in t], "the refusal's text")
    _, ack = reset(gcs, 0.0, 95.0, 0.0)  # refused before disarming, as the sim would
    assert ack.result == _M.MAV_RESULT_DENIED
    gcs.wait(lambda: [t for t in gcs.texts[n:] if "reset refused: pitch 95" in t], "its text")
    _, ack = reset(gcs, 0.0, 0.0, 0.0, 5000.0)  # the simulator refuses: its result, its text
    assert ack.result == _M.MAV_RESULT_DENIED
    gcs.wait(lambda: [t for t in gcs.texts[n:] if "sim: reset rejected" in t], "sim text")
    # a second reset while one is pending: TEMPORARILY_REJECTED, the first goes through
    start = len(gcs.heard)
    for _ in range(2):
        gcs.send(_M.MAVLink_command_long_message(1, 1, RESET, 0, *[math.nan] * 7))
    gcs.wait(lambda: len([m for _, m in gcs.heard[start:] if m.get_type() == "COMMAND_ACK"
                          and m.command == RESET]) >= 2, "two reset ACKs")
    results = sorted(m.result for _, m in gcs.heard[start:]
                     if m.get_type() == "COMMAND_ACK" and m.command == RESET)
    assert results == sorted([_M.MAV_RESULT_ACCEPTED, _M.MAV_RESULT_TEMPORARILY_REJECTED])

