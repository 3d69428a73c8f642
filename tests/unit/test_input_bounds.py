"""Documented ranges of the parameters and bounds of disturbances (issue 10, defects 2, 3)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from vehicle_core import from_gcs, with_sample

from airframe.capability import DISTURBANCE_MULTIPLE, MAX_DISTURBANCE_S, Capability
from airframe.vehicle import load_vehicle
from autopilot.clock import SampleClock
from autopilot.core import FlightCore
from autopilot.params import KAPPA_MIN_FRACTION, ParamStore, kappa_floor_nm
from autopilot.services import Services
from autopilot.services.effects import Reply, Text, ToSim
from mavlink_dialect import mavlink as M
from mavlink_dialect.params_wire import ParamType, encode_wire, param_value, to_float32
from sitl.hil_messages import disturbance_from_message
from sitl.sim_core import ServeConfig, SimCore

VEHICLE = load_vehicle()
CAP = Capability.of(VEHICLE)


def vehicle_store() -> ParamStore:
    return ParamStore.for_vehicle(hover_thrust=0.58, capability=CAP)


def vehicle_core() -> FlightCore:
    clock = SampleClock()
    clock.set_us(1_000_000)
    return FlightCore(VEHICLE, vehicle_store(), clock, system_id=1, component_id=1,
                      lockstep=True)


def param_set(name: str, value: float) -> Any:
    return from_gcs(M.MAVLink_param_set_message(1, 1, name.encode(),
                                                encode_wire(value, ParamType.REAL32),
                                                int(ParamType.REAL32)))


# ----------------------------------------------------------------------------- defect 2
def test_paper_capability_matches_eq_43() -> None:
    assert CAP.torque_nm == pytest.approx((0.4426, 0.4426, 0.1541), abs=1e-4)
    assert CAP.max_thrust_n == pytest.approx(7.87, abs=0.01)
    assert CAP.rate_range_rad_s == pytest.approx((math.radians(300.0),) * 3)


@pytest.mark.parametrize("store", [ParamStore.for_vehicle, "vehicle"])
def test_a_vanishing_kappa_is_refused_with_the_reason(store: Any) -> None:
    s = vehicle_store() if store == "vehicle" else store(hover_thrust=0.5)
    before = s.value("ATT_KAPPA")
    r = s.set("ATT_KAPPA", 1e-45)
    assert not r.accepted and not r.changed
    assert r.reason is not None and "below" in r.reason and "Theorem 1" in r.reason
    assert s.value("ATT_KAPPA") == before


def test_the_kappa_floor_itself_is_accepted() -> None:
    s = vehicle_store()
    floor = kappa_floor_nm(s.gains().gamma_max_nm)
    assert floor == pytest.approx(KAPPA_MIN_FRACTION * 0.15 / 2.0, rel=1e-6)
    r = s.set("ATT_KAPPA", floor)
    assert r.accepted, r.reason
    assert s.value("ATT_KAPPA") == to_float32(floor)
    assert not s.set("ATT_KAPPA", floor * 0.99).accepted


@pytest.mark.parametrize(("name", "bad", "good"), [
    ("ATT_GMAX_X", 0.45, 0.4426),      # above the deliverable 0.4426 N m
    ("ATT_GMAX_Z", 0.16, 0.154),       # above the deliverable 0.1541 N m
    ("ATT_RHO_X", 5.3, 5.2),           # above the 300 deg/s = 5.236 rad/s gyro range
    ("ATT_RHO_Z", 0.05, 0.1),          # below the 0.1 rad/s floor
    ("SIM_TWIST_X", 0.9, 0.88),        # beyond 2 x 0.4426 N m
    ("SIM_TWIST_Z", -0.31, -0.3),      # beyond 2 x 0.1541 N m
])
def test_airframe_bounds_of_the_table(name: str, bad: float, good: float) -> None:
    s = vehicle_store()
    r = s.set(name, bad)
    assert not r.accepted and r.reason is not None and "outside" in r.reason
    assert s.set(name, good).accepted


def test_every_parameter_has_a_documented_range() -> None:
    for d in vehicle_store().definitions:
        assert d.min is not None and d.max is not None and d.reason, d.name


def test_paper_defaults_stay_accepted() -> None:
    s = vehicle_store()
    assert s.gains().kappa == to_float32(0.075)
    assert s.set("ATT_KAPPA", 0.075).accepted


def test_param_set_of_a_vanishing_kappa_is_refused_on_the_wire() -> None:
    core = vehicle_core()
    effects = Services(core, persistent_params=True).handle(param_set("ATT_KAPPA", 1e-45))
    texts = [e for e in effects if isinstance(e, Text)]
    replies = [e.msg for e in effects if isinstance(e, Reply)]
    assert len(texts) == 1 and "ATT_KAPPA" in texts[0].text and "below" in texts[0].text
    assert len(replies) == 1 and replies[0].get_type() == "PARAM_VALUE"
    assert param_value(replies[0]) == pytest.approx(0.075)
    assert core.params.gains().kappa == to_float32(0.075)


# ----------------------------------------------------------------------------- defect 3
def test_disturbance_bounds() -> None:
    limit = CAP.disturbance_torque_nm
    assert limit == pytest.approx(tuple(DISTURBANCE_MULTIPLE * t for t in CAP.torque_nm))
    assert CAP.disturbance_reason(limit, (0.0, 0.0, CAP.disturbance_force_n), 1.0) is None
    assert CAP.disturbance_reason((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), MAX_DISTURBANCE_S) is None
    for torque, force, duration, fragment in (
            ((1e30, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3, "torque x"),
            ((0.0, 0.0, -0.31), (0.0, 0.0, 0.0), 0.3, "torque z"),
            ((0.0, 0.0, 0.0), (12.0, 12.0, 0.0), 0.3, "force"),
            ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 601.0, "duration"),
            ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), -1.0, "duration"),
            ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, "non-finite")):
        reason = CAP.disturbance_reason(torque, force, duration)
        assert reason is not None and fragment in reason


def ba_disturbance(torque: Any, force: Any = (0.0, 0.0, 0.0), duration_s: float = 0.3) -> Any:
    return from_gcs(M.MAVLink_ba_disturbance_message(1, 0, 0, duration_s, list(torque),
                                                     list(force), 0))


def test_simulator_refuses_a_huge_disturbance() -> None:
    core = SimCore(VEHICLE, ServeConfig())
    texts = core.disturbance(ba_disturbance((1e30, 0.0, 0.0)))
    assert texts and "sim: disturbance rejected: torque x" in texts[0].text
    assert core.schedule.active == []
    assert disturbance_from_message(ba_disturbance((0, 0, 0), (0, 0, 1e30)), 0.0).startswith(
        "force")
    texts = core.disturbance(ba_disturbance((0.05, 0.0, 0.0)))
    assert "rejected" not in texts[0].text and len(core.schedule.active) == 1


def test_autopilot_refuses_a_huge_disturbance_message() -> None:
    core = vehicle_core()
    with_sample(core)
    services = Services(core, persistent_params=False)
    effects = services.handle(ba_disturbance((1e30, 0.0, 0.0)))
    assert not [e for e in effects if isinstance(e, ToSim)]
    (text,) = [e for e in effects if isinstance(e, Text)]
    assert "disturbance refused: torque x" in text.text and text.to_sender
    assert [type(e) for e in services.handle(ba_disturbance((0.05, 0.0, 0.0)))] == [ToSim]


def test_autopilot_denies_a_huge_disturbance_command() -> None:
    core = vehicle_core()
    with_sample(core)
    services = Services(core, persistent_params=False)

    def run(*p: float) -> tuple[int, list[Any]]:
        effects = services.handle(from_gcs(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_BA_DISTURBANCE, 0, *p)))
        (ack,) = [e.msg for e in effects if isinstance(e, Reply)]
        return ack.result, effects

    result, effects = run(1e30, 0, 0, 0, 0, 0, 0.3)
    assert result == M.MAV_RESULT_DENIED
    assert not [e for e in effects if isinstance(e, ToSim)]
    assert any("disturbance refused: torque x" in e.text for e in effects
               if isinstance(e, Text))
    result, effects = run(0, 0, 0, 0, 0, -20.0, 0.3)
    assert result == M.MAV_RESULT_DENIED
    result, effects = run(0.05, 0, 0, 0, 0, 0, 0.3)
    assert result == M.MAV_RESULT_ACCEPTED and [e for e in effects if isinstance(e, ToSim)]


def test_sim_twist_beyond_the_bound_is_refused_on_the_wire() -> None:
    core = vehicle_core()
    with_sample(core)
    effects = Services(core, persistent_params=False).handle(param_set("SIM_TWIST_X", 1e30))
    assert any(isinstance(e, Text) and "SIM_TWIST_X" in e.text for e in effects)
    assert core.params.value("SIM_TWIST_X") == 0.0
