"""The parameter service, setpoints and the control step, called directly (no sockets)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from vehicle_core import from_gcs, make_core, with_sample

from autopilot.core import FlightCore
from autopilot.modes import FlightMode
from autopilot.services import Services
from autopilot.services.effects import Broadcast, Reply, SaveParams, Text, ToSim
from autopilot.services.parameters import ParameterService
from autopilot.services.setpoints import set_attitude_target
from mavlink_dialect import mavlink as M
from mavlink_dialect.params_wire import ParamType, encode_wire, param_name, param_value


def param_set(name: str, value: float, kind: ParamType = ParamType.REAL32,
              target: int = 1) -> Any:
    return from_gcs(M.MAVLink_param_set_message(target, 1, name.encode(),
                                                encode_wire(value, kind), int(kind)))


@pytest.fixture
def core() -> FlightCore:
    return make_core()


def test_list_is_every_value_in_index_order(core: FlightCore) -> None:
    effects = ParameterService(core, persistent=False).request_list(
        from_gcs(M.MAVLink_param_request_list_message(1, 1)))
    assert all(isinstance(e, Reply) for e in effects)
    msgs = [e.msg for e in effects]
    assert [m.param_index for m in msgs] == list(range(core.params.count))
    assert [param_name(m) for m in msgs] == list(core.params.names)
    assert {m.param_count for m in msgs} == {core.params.count}


def test_read_by_name_and_index_and_unknown(core: FlightCore) -> None:
    service = ParameterService(core, persistent=False)
    (by_name,) = service.request_read(from_gcs(M.MAVLink_param_request_read_message(
        1, 1, b"ATT_KAPPA", -1)))
    assert param_name(by_name.msg) == "ATT_KAPPA"
    assert param_value(by_name.msg) == pytest.approx(core.params.value("ATT_KAPPA"))
    (by_index,) = service.request_read(from_gcs(M.MAVLink_param_request_read_message(
        1, 1, b"", 2)))
    assert param_name(by_index.msg) == core.params.names[2]
    effects = service.request_read(from_gcs(M.MAVLink_param_request_read_message(
        1, 1, b"NO_SUCH", -1)))
    assert [type(e) for e in effects] == [Reply, Text]
    assert effects[0].msg.get_type() == "PARAM_ERROR"
    assert effects[0].msg.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert effects[1].to_sender and "NO_SUCH" in effects[1].text


def test_accepted_set_is_broadcast_saved_and_changes_the_law(core: FlightCore) -> None:
    service = ParameterService(core, persistent=True)
    effects = service.set(param_set("ATT_KAPPA", 0.05))
    assert [type(e) for e in effects] == [Broadcast, SaveParams]
    assert param_value(effects[0].msg) == pytest.approx(0.05)
    assert core.law.gains.kappa == pytest.approx(0.05)
    assert core.controller.law is core.law
    # the same value again: broadcast (as PX4 echoes every set), nothing to save
    assert [type(e) for e in service.set(param_set("ATT_KAPPA", 0.05))] == [Broadcast]
    assert [type(e) for e in ParameterService(core, persistent=False).set(
        param_set("ATT_KAPPA", 0.06))] == [Broadcast]


def test_theorem1_refusal_keeps_the_value_and_says_why(core: FlightCore) -> None:
    kappa = core.params.value("ATT_KAPPA")
    gmax_min = min(core.params.value(f"ATT_GMAX_{a}") for a in "XYZ")
    effects = ParameterService(core, persistent=True).set(param_set("ATT_KAPPA",
                                                                    gmax_min * 0.6))
    assert [type(e) for e in effects] == [Text, Reply]
    assert effects[0].to_sender and "ATT_KAPPA" in effects[0].text
    assert param_value(effects[1].msg) == pytest.approx(kappa)
    assert core.law.gains.kappa == pytest.approx(kappa)


def test_unknown_name_and_other_system(core: FlightCore) -> None:
    service = ParameterService(core, persistent=False)
    effects = service.set(param_set("NOPE", 1.0))
    assert effects[0].msg.get_type() == "PARAM_ERROR" and effects[0].msg.param_index == -1
    assert service.set(param_set("ATT_KAPPA", 0.05, target=9)) == []


def test_sim_twist_time_sends_the_twist_torque(core: FlightCore) -> None:
    service = ParameterService(core, persistent=False)
    service.set(param_set("SIM_TWIST_Z", 0.12))
    effects = service.set(param_set("SIM_TWIST_TIME", 300, ParamType.INT32))
    assert [type(e) for e in effects] == [Broadcast, Text]  # no simulator
    core.state.sim_connected = True
    effects = service.set(param_set("SIM_TWIST_TIME", 250, ParamType.INT32))
    (to_sim,) = [e for e in effects if isinstance(e, ToSim)]
    assert list(to_sim.msg.torque_nm) == pytest.approx([0.0, 0.0, 0.12])
    assert to_sim.msg.duration_s == pytest.approx(0.25)


def test_setpoint_rejected_keeps_the_reference(core: FlightCore) -> None:
    before = core.state.target
    effects = set_attitude_target(core, from_gcs(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, [0.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)))
    assert len(effects) == 1 and "rejected" in effects[0].text
    assert core.state.target == before and core.state.last_setpoint_us is None


def test_setpoint_is_held_float32_exact(core: FlightCore) -> None:
    q = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)
    set_attitude_target(core, from_gcs(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, list(q), 0.0, 0.0, 0.0, 0.61)))
    msg = from_gcs(M.MAVLink_attitude_target_message(0, 0, core.state.target.q, 0, 0, 0,
                                                     core.state.target.thrust))
    assert tuple(msg.q) == core.state.target.q and msg.thrust == core.state.target.thrust
    assert core.state.last_setpoint_us == core.now_us


def test_services_route_by_message_name(core: FlightCore) -> None:
    services = Services(core, persistent_params=False)
    assert services.handles("PARAM_SET") and not services.handles("HEARTBEAT")
    effects = services.handle(from_gcs(M.MAVLink_timesync_message(0, 123)))
    assert effects[0].msg.tc1 == core.now_us * 1000 and effects[0].msg.ts1 == 123
    effects = services.handle(from_gcs(M.MAVLink_mission_request_list_message(1, 1, 0)))
    assert effects[0].msg.get_type() == "MISSION_COUNT" and effects[0].msg.count == 0


def test_control_step_stops_the_motors_when_disarmed(core: FlightCore) -> None:
    with_sample(core, (math.cos(0.2), math.sin(0.2), 0.0, 0.0))
    out, text = core.step()
    assert text is None and core.state.commands == (0.0, 0.0, 0.0, 0.0)
    assert core.state.q_ref == core.modes.hold_q and core.state.thrust == core.hover_thrust
    assert out.law.gamma_nm[0] < 0.0  # the law still computes: it pushes back the roll
    core.state.armed = True
    core.step()
    assert core.state.commands == out.motor_commands and max(out.motor_commands) > 0.0


def test_control_step_falls_back_from_offboard_without_setpoints(core: FlightCore) -> None:
    with_sample(core)
    set_attitude_target(core, from_gcs(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.7)))
    core.modes.request(FlightMode.OFFBOARD, core.now_us, core.state.last_setpoint_us,
                       core.state.sample.q)
    _, text = core.step()
    assert text is None and core.state.thrust == pytest.approx(0.7)
    core.clock.set_us(core.now_us + 2_000_000)
    _, text = core.step()
    assert text is not None and "STABILIZED" in text and core.mode is FlightMode.STABILIZED
    assert core.state.thrust == core.hover_thrust
