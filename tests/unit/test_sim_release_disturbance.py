"""BA_DISTURBANCE ``time_base`` RELEASE in the simulator core: timed from the release.

The core is flown as the autopilot would fly it, commands answering each sample, and its
true attitude compared with :func:`sitl.simulation.simulate` of the same scenario with the
same disturbance, bit for bit: a disturbance one period late (what ``gcs fly`` had when it
sent a push at 0 s on the release's text) or shortened by the hold gives another state.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from sitl.disturbance import AfterRelease, Disturbance
from sitl.hil_messages import release_timing
from sitl.scenarios import SCENARIOS
from sitl.sim_core import ServeConfig, SimCore
from sitl.simulation import Trajectory, simulate

M = mavlink
VEHICLE = load_vehicle()
PERIOD_S = VEHICLE.control_period_s
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
SEED = 11
PAPER = SCENARIOS["paper-stabilization"]
PUSH_NM = (0.0625, 0.0, 0.0)  # N m, exact in float32 (the wire)
RELEASE = M.BA_DISTURBANCE_TIME_BASE_RELEASE


def ba_disturbance(start_us: int, duration_s: float, *, time_base: int = RELEASE) -> Any:
    """A BA_DISTURBANCE as the autopilot forwards it: packed and parsed (MAVLink 2)."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = M.MAVLink_ba_disturbance_message(1, SIM_COMPONENT_ID, start_us, duration_s,
                                             list(PUSH_NM), [0.0, 0.0, 0.0], 0,
                                             time_base).pack(mav)
    return M.MAVLink(None).decode(bytearray(frame))


def reference(*disturbances: Disturbance) -> Trajectory:
    return simulate(replace(PAPER, disturbances=disturbances), BoundedLaw(Gains.paper()),
                    VEHICLE, seed=SEED)


def core() -> SimCore:
    return SimCore(VEHICLE, ServeConfig(init_euler_deg=PAPER.init_euler_deg, seed=SEED))


def command(c: SimCore, motors: Any, armed: bool) -> list[Any]:
    """Answer the current sample with ``motors``; advance one period; its texts."""
    msg = M.MAVLink_hil_actuator_controls_message(
        c.plant.t_us, [*motors] + [0.0] * 12, ARMED if armed else 0, 1)
    assert c.actuator(msg, lockstep=True)
    return [t.text for t in c.step()]


def hold(c: SimCore, periods: int) -> None:
    for _ in range(periods):
        assert command(c, (0.0,) * 4, armed=False) == []


def fly(c: SimCore, ref: Trajectory, periods: int,
        at: dict[int, Any] | None = None) -> tuple[list[np.ndarray], list[str]]:
    """From the release: commands from ``ref``'s samples; the true attitude after each."""
    ctrl = AttitudeController(BoundedLaw(Gains.paper()), VEHICLE.geometry)
    q, texts = [], []
    for j in range(periods):
        if at and j in at:
            texts += [t.text for t in c.disturbance(at[j])]
        _, att = c.sample()
        assert (att.q1, att.q2, att.q3, att.q4) == tuple(ref.q_meas[j])  # same samples
        out = ctrl.step(ref.q_meas[j].tolist(), ref.omega_meas_rad_s[j].tolist(),
                        quat.IDENTITY, VEHICLE.hover_thrust_n)
        texts += command(c, out.motor_commands, armed=True)
        q.append(np.array(c.plant.q))
    return q, texts


@pytest.mark.parametrize("held", [1, 20, 77])
def test_at_the_release_received_while_held_acts_in_the_release_period(held: int) -> None:
    push = Disturbance(0.0, 0.1, PUSH_NM)  # 8 periods, from period 0
    ref, calm = reference(push), reference()
    c = core()
    (answer,) = [t.text for t in c.disturbance(ba_disturbance(0, 0.1))]
    assert answer == "sim: disturbance at release + 0.000 s for 0.100 s"
    hold(c, held)  # longer than the push (20, 77): "now" would have ended before the release
    q, texts = fly(c, ref, 20)
    t0 = held * PERIOD_S
    assert texts == [f"sim: released at t={t0:.3f} s",
                     f"sim: disturbance at t={t0:.3f} s for 0.100 s"]
    assert c.hold.released_at_s == t0
    assert not np.array_equal(ref.q[1], calm.q[1])  # the release period feels the push
    for j, qj in enumerate(q, start=1):
        np.testing.assert_array_equal(qj, ref.q[j], err_msg=f"period {j} after the release")


def test_after_the_release_counts_from_it() -> None:
    push = Disturbance(0.25, 0.1, PUSH_NM)  # 0.25 s = 19 periods, whole microseconds
    ref = reference(push)
    c = core()
    hold(c, 13)
    q, texts = fly(c, ref, 40, at={5: ba_disturbance(250_000, 0.1)})
    t0 = 13 * PERIOD_S
    assert f"sim: disturbance at t={t0 + 0.25:.3f} s for 0.100 s" in texts
    for j, qj in enumerate(q, start=1):
        np.testing.assert_array_equal(qj, ref.q[j], err_msg=f"period {j} after the release")


def test_a_start_in_the_past_applies_for_what_is_left() -> None:
    c = core()
    hold(c, 4)
    fly(c, reference(), 10)
    (answer,) = [t.text for t in c.disturbance(ba_disturbance(0, 0.5))]
    assert answer == f"sim: disturbance at t={4 * PERIOD_S:.3f} s for 0.500 s"
    torque, _ = c.plant.disturbance(c.schedule.active)
    assert torque == PUSH_NM  # acting now, at period 10 after the release


def test_a_reset_clears_a_waiting_disturbance() -> None:
    c = core()
    c.disturbance(ba_disturbance(0, 0.1))
    assert len(c.schedule.waiting) == 1
    reset = M.MAVLink_command_long_message(1, SIM_COMPONENT_ID, M.MAV_CMD_BA_SIM_RESET, 0,
                                           *PAPER.init_euler_deg, 0.0, 0.0, 0.0, 10.0)
    reset._header = M.MAVLink_header(reset.id, srcSystem=1, srcComponent=1)
    assert c.command_long(reset)[0].result == M.MAV_RESULT_ACCEPTED
    assert c.schedule.waiting == [] and c.hold.released_at_s is None
    hold(c, 3)
    ref = reference()
    q, texts = fly(c, ref, 12)
    assert not [t for t in texts if "disturbance" in t] and c.schedule.active == []
    for j, qj in enumerate(q, start=1):
        np.testing.assert_array_equal(qj, ref.q[j])


def test_without_the_hold_the_release_is_the_first_period_flown_armed() -> None:
    c = SimCore(VEHICLE, ServeConfig(seed=SEED, hold=False))
    c.disturbance(ba_disturbance(100_000, 0.2))
    hold(c, 6)  # disarmed: no release yet
    assert c.hold.released_at_s is None and len(c.schedule.waiting) == 1
    texts = command(c, (0.5,) * 4, armed=True)
    assert texts == [f"sim: disturbance at t={6 * PERIOD_S + 0.1:.3f} s for 0.200 s"]
    assert c.schedule.active[0].start_s == 6 * PERIOD_S + 0.1


def test_time_bases_on_the_wire() -> None:
    c = core()
    (bad,) = c.disturbance(ba_disturbance(0, 0.1, time_base=7))
    assert bad.severity == M.MAV_SEVERITY_WARNING
    assert bad.text == "sim: disturbance rejected: unknown time_base 7"
    # time_base 0, the default, is what a sender without the extension field gives: "now"
    old = ba_disturbance(0, 0.1, time_base=M.BA_DISTURBANCE_TIME_BASE_SIMULATION)
    assert old.time_base == 0 and len(old.get_msgbuf()) < len(ba_disturbance(0, 0.1).get_msgbuf())
    assert c.disturbance(old)[0].text == "sim: disturbance at t=0.000 s for 0.100 s"
    assert ba_disturbance(5, 0.1).time_base == RELEASE


# 0.0131584 s and 0.1052636 s: less than half a microsecond after the start of period 1
# and 8 less 0.5 us: in process they act from periods 2 and 8, their whole microseconds
# rounded (13158, 105264 us) would act from 1 and 9.
@pytest.mark.parametrize("at_s", [0.0, 0.1, 0.25, 1 / 76, 0.0131584, 0.0131574, 0.1052636,
                                  2.3456789, 5.0, 6.0, 12.3])
@pytest.mark.parametrize("duration_s", [0.0, 0.004, 0.1, 0.2, 0.25, 0.3, 2.5, 600.0])
def test_release_timing_acts_over_the_periods_simulate_does(at_s: float,
                                                            duration_s: float) -> None:
    """gcs fly's start and duration, over the wire (float32) from any release period.

    0.0131584 s + 0.25 s ends 0.01 us from the start of period 20 less 0.5 us, closer than
    float32 resolves 0.25 s: that duration is sent as the middle of period 19.
    """
    d = Disturbance(at_s, duration_s, PUSH_NM)
    start_us, wire_s = release_timing(d, PERIOD_S)
    assert wire_s == float(np.float32(wire_s))
    sent = AfterRelease(Disturbance(start_us / 1e6, wire_s, PUSH_NM))
    last = math.ceil((at_s + duration_s) / PERIOD_S) + 2
    in_process = [j for j in range(last) if d.active(j * PERIOD_S)]
    assert in_process == list(d.periods(PERIOD_S))
    for k0 in (0, 1, 13, 76, 4321, 760_001):
        scheduled = sent.at(k0 * PERIOD_S)
        flown = [j for j in range(last) if scheduled.active((k0 + j) * PERIOD_S)]
        assert flown == in_process, (k0, start_us, wire_s)


@pytest.mark.parametrize("rate_hz", [76.0, 100.0, 128.0, 250.0, 256.0, 640.0, 77.7])
def test_release_timing_holds_at_other_ahrs_rates(rate_hz: float) -> None:
    """At 128, 256, 640 Hz ``j T`` can end in exactly .5 us: rounded to the nearest (half to
    even) it started a period late for some release periods (review R1)."""
    period_s = 1.0 / rate_hz
    for at_s in (0.0, 3 * period_s, 0.05, 0.5, 1.05, 2.35, 5.0):
        d = Disturbance(at_s, 0.2, PUSH_NM)
        start_us, wire_s = release_timing(d, period_s)
        sent = AfterRelease(Disturbance(start_us / 1e6, wire_s, PUSH_NM))
        last = math.ceil((at_s + 0.2) / period_s) + 2
        in_process = [j for j in range(last) if d.active(j * period_s)]
        for k0 in range(0, 2001, 7):
            scheduled = sent.at(k0 * period_s)
            flown = [j for j in range(last) if scheduled.active((k0 + j) * period_s)]
            assert flown == in_process, (rate_hz, at_s, k0, start_us)
