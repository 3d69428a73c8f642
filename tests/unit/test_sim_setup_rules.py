"""MAV_CMD_BA_SIM_SETUP in the simulator core and its checks (:mod:`sitl.sim_setup`), no sockets.

A setup is stored and changes nothing until the next reset; after that reset the flight is
the flight of a core started with the same options, bit for bit (the property the
regression runner builds on: one stack flies every scenario of its model).
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from test_sim_reset import PAPER, VEHICLE, controller, fly, reset_msg, texts

from mavlink_dialect import mavlink
from mavlink_dialect.constants import seed_of, seed_params, sim_setup_reason
from sitl.plant import Model
from sitl.sim_core import ServeConfig, SimCore
from sitl.sim_setup import SimSetup, setup_request

NAN = math.nan
SETUP = mavlink.MAV_CMD_BA_SIM_SETUP
OWN = VEHICLE.ahrs.rate_range_deg_s


def setup_msg(*params: float) -> Any:
    return reset_msg(*params, command=SETUP)


def ack(messages: list[Any]) -> int:
    (a,) = [m for m in messages if m.get_type() == "COMMAND_ACK"]
    assert a.command == SETUP and (a.target_system, a.target_component) == (1, 1)
    return int(a.result)


def same_flight(a: list[Any], b: list[Any]) -> None:
    """Every period's messages equal, the AHRS, the truth and the barometer to the bit."""
    assert len(a) == len(b)
    for pa, pb in zip(a, b, strict=True):
        assert [m.get_type() for m in pa] == [m.get_type() for m in pb]
        sa, sb = pa[-1], pb[-1]
        assert (sa.q1, sa.q2, sa.q3, sa.q4, sa.rollspeed, sa.yawspeed) == \
            (sb.q1, sb.q2, sb.q3, sb.q4, sb.rollspeed, sb.yawspeed)
        ha, hb = pa[-2], pb[-2]
        assert (ha.attitude_quaternion, ha.alt, ha.vz) == (hb.attitude_quaternion, hb.alt, hb.vz)
        if pa[0].get_type() == "HIL_SENSOR":
            assert pa[0].abs_pressure == pb[0].abs_pressure


@pytest.mark.parametrize("seed", [0, 7, 2**24 + 5, 2**48 - 1])
def test_seed_halves_round_trip_through_float32(seed: int) -> None:
    low, high = seed_params(seed)
    wire = mavlink.MAVLink_command_long_message(1, 25, SETUP, 0, low, high, 1, 0, 0, 0, 0)
    back = mavlink.MAVLink(None).decode(bytearray(wire.pack(mavlink.MAVLink(None))))
    assert seed_of(back.param1, back.param2) == seed


def test_seed_beyond_48_bits_is_refused_by_the_sender() -> None:
    with pytest.raises(ValueError, match="2\\*\\*48"):
        seed_params(2**48)


@pytest.mark.parametrize(("params", "needle"), [
    ((0.5, 0, 1, 0, 0, 0, 0), "param1 (seed low 24 bits) must be an integer 0..16777215"),
    ((0, 2.0**24, 1, 0, 0, 0, 0), "param2 (seed high 24 bits)"),
    ((0, 0, -1.0, 0, 0, 0, 0), "param3 (noise) must be 0 (off) or 1 (on), got -1"),
    ((0, 0, 1, 2, 0, 0, 0), "param4 (test stand) must be 0 (off) or 1 (on), got 2"),
    ((0, 0, 1, 0, 5.0, 0, 0), "param5 (roll rate-gyro range) must be 0 (the vehicle's own) "
     "or 10..5000 deg/s, got 5"),
    ((0, 0, 1, 0, 0, 0, math.inf), "param7 (yaw rate-gyro range)"),
    ((math.inf, 0, 1, 0, 0, 0, 0), "param1"),
    ((0, 0, 1), "7 params expected, got 3"),
])
def test_bad_values_are_named(params: tuple[float, ...], needle: str) -> None:
    why = sim_setup_reason(params)
    assert why is not None and why.startswith(needle), why


def test_nan_keeps_and_zero_is_the_vehicles_own() -> None:
    current = SimSetup(seed=2**24 * 3 + 11, noise=False, test_stand=True,
                       rate_range_deg_s=(250.0, 250.0, 250.0))
    kept = setup_request((NAN,) * 7, current, Model.QUADROTOR, OWN)
    assert kept == current
    half = setup_request((5.0, NAN, NAN, NAN, 0.0, NAN, NAN), current, Model.QUADROTOR, OWN)
    assert isinstance(half, SimSetup)
    assert half.seed == 2**24 * 3 + 5 and half.rate_range_deg_s == (OWN[0], 250.0, 250.0)
    own = setup_request((0, 0, 1, 0, 0, 0, 0), current, Model.QUADROTOR, OWN)
    assert own == SimSetup(0, True, False, None)


def test_test_stand_is_refused_on_the_rigid_body() -> None:
    why = setup_request((NAN, NAN, NAN, 1.0, NAN, NAN, NAN),
                        SimSetup(0, True, False, None), Model.RIGID_BODY, OWN)
    assert why == "param4 (test stand) locks the quadrotor's translation; the rigid body has none"
    core = SimCore(VEHICLE, ServeConfig(model=Model.RIGID_BODY))
    answer = core.command_long(setup_msg(NAN, NAN, NAN, 1.0))
    assert ack(answer) == mavlink.MAV_RESULT_DENIED
    assert texts(answer) == [f"sim: setup rejected: {why}"] and core.pending_setup is None


def test_a_setup_changes_nothing_until_the_reset() -> None:
    plain = SimCore(VEHICLE, ServeConfig(seed=0, init_euler_deg=PAPER))
    ref = fly(plain, controller(), 60)
    core = SimCore(VEHICLE, ServeConfig(seed=0, init_euler_deg=PAPER))
    first = fly(core, controller(), 30)
    answer = core.command_long(setup_msg(*seed_params(7), 0.0, 1.0, 250.0, 250.0, 250.0))
    assert ack(answer) == mavlink.MAV_RESULT_ACCEPTED
    assert texts(answer) == ["sim: setup for the next reset: seed 7, noise off, test stand "
                             "on, rate range 250 250 250 deg/s"]
    same_flight(ref, first + fly(core, controller(), 30))  # stored only: the same flight
    assert core.config.seed == 0 and not core.plant.locked_translation


def test_setup_then_reset_is_a_fresh_core_with_those_options() -> None:
    options = dict(seed=2**30 + 7, noise=True, test_stand=True,
                   rate_range_deg_s=(250.0, 250.0, 250.0))
    fresh = SimCore(VEHICLE, ServeConfig(init_euler_deg=PAPER, init_rates_deg_s=(200, 0, 0),
                                         **options))  # type: ignore[arg-type]
    fly(fresh, controller(), 4, armed=False)
    ref = fly(fresh, controller(), 200)

    core = SimCore(VEHICLE, ServeConfig(seed=0))
    fly(core, controller(), 90)  # another flight on seed 0
    low, high = seed_params(options["seed"])  # type: ignore[arg-type]
    assert ack(core.command_long(setup_msg(low, high, 1.0, 1.0, 250.0, 250.0, 250.0))) == \
        mavlink.MAV_RESULT_ACCEPTED
    reset = core.command_long(reset_msg(*PAPER, 200.0, 0.0, 0.0, 10.0))
    assert [m.result for m in reset if m.get_type() == "COMMAND_ACK"] == \
        [mavlink.MAV_RESULT_ACCEPTED]
    assert core.pending_setup is None and core.plant.locked_translation
    fly(core, controller(), 9, armed=False)  # held another time
    same_flight(ref, fly(core, controller(), 200))


def test_noise_off_and_back_on() -> None:
    quiet = SimCore(VEHICLE, ServeConfig(seed=4, noise=False, init_euler_deg=PAPER))
    ref_quiet = fly(quiet, controller(), 80)
    noisy = SimCore(VEHICLE, ServeConfig(seed=4, init_euler_deg=PAPER))
    ref_noisy = fly(noisy, controller(), 80)
    core = SimCore(VEHICLE, ServeConfig(seed=4))
    core.command_long(setup_msg(NAN, NAN, 0.0))
    core.command_long(reset_msg(*PAPER, 0.0, 0.0, 0.0, 10.0))
    same_flight(ref_quiet, fly(core, controller(), 80))
    core.command_long(setup_msg(NAN, NAN, 1.0))
    core.command_long(reset_msg(*PAPER, 0.0, 0.0, 0.0, 10.0))
    same_flight(ref_noisy, fly(core, controller(), 80))


def test_a_tumble_beyond_the_gyro_range_starts_after_a_setup() -> None:
    """Corollary 2 on a running simulator: a 250 deg/s gyro, a reset at 400 deg/s."""
    core = SimCore(VEHICLE, ServeConfig())
    core.command_long(setup_msg(NAN, NAN, NAN, NAN, 250.0, 250.0, 250.0))
    answer = core.command_long(reset_msg(0.0, 0.0, 0.0, 400.0, -400.0, 300.0, 50.0))
    assert texts(answer)[0].startswith("sim: reset at t=")
    assert core.plant.ahrs_params.rate_range_deg_s == (250.0, 250.0, 250.0)
    att = core.sample()[1]
    assert max(abs(math.degrees(w)) for w in (att.rollspeed, att.pitchspeed, att.yawspeed)) \
        == pytest.approx(250.0, abs=1.0)  # the gyro saturates
    answer = core.command_long(reset_msg(0.0, 0.0, 0.0, 2001.0))
    assert texts(answer) == ["sim: reset rejected: roll rate 2001 deg/s outside +-2000 deg/s"]
