"""MAV_CMD_INJECT_FAILURE in the autopilot (:mod:`autopilot.services.failure_injection`)."""

from __future__ import annotations

from typing import Any

import pytest
from vehicle_core import KeptLink, from_gcs, make_core

from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.core import FlightCore
from autopilot.modes import FlightMode
from autopilot.services import Services
from autopilot.services.effects import Reply, Text, ToSim
from autopilot.services.failure_injection import DISABLED_TEXT, FAILURE_TIMEOUT_US
from autopilot.state import Sample
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.links import encode_frame, make_codec

INJECT = M.MAV_CMD_INJECT_FAILURE
MOTOR, OFF = M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF
PERIOD_US = 13_158
SIM = make_codec(1, SIM_COMPONENT_ID)


def inject(services: Services, *p: float) -> list[Any]:
    params = [*p, *[0.0] * 7][:7]
    return services.handle(from_gcs(M.MAVLink_command_long_message(1, 1, INJECT, 0, *params)))


def acks(effects: list[Any]) -> list[int]:
    return [e.msg.result for e in effects if isinstance(e, Reply)
            and e.msg.get_type() == "COMMAND_ACK" and e.msg.command == INJECT]


def texts(effects: list[Any]) -> list[str]:
    return [e.text for e in effects if isinstance(e, Text)]


def enable(core: FlightCore) -> None:
    core.params.set("SYS_FAILURE_EN", 1)


def test_sys_failure_en_is_px4s_parameter_default_off() -> None:
    core = make_core()
    assert core.params.value("SYS_FAILURE_EN") == 0
    d = core.params.definition("SYS_FAILURE_EN")
    assert d is not None and (d.min, d.max, d.type.name) == (0, 1, "INT32")


def test_disabled_is_denied_with_px4s_text() -> None:
    core = make_core()
    core.state.sim_connected = True
    effects = inject(Services(core, persistent_params=False), MOTOR, OFF, 1)
    assert acks(effects) == [M.MAV_RESULT_DENIED] and texts(effects) == [DISABLED_TEXT]
    assert not any(isinstance(e, ToSim) for e in effects) and core.pending_failure is None


def test_without_a_simulator_it_is_temporarily_rejected() -> None:
    core = make_core()
    enable(core)
    effects = inject(Services(core, persistent_params=False), MOTOR, OFF, 1)
    assert acks(effects) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert texts(effects) == ["failure injection refused: no simulator link"]


def test_enabled_it_is_forwarded_and_acked_later_one_at_a_time() -> None:
    core = make_core()
    enable(core)
    core.state.sim_connected = True
    core.sim_system_id = 7
    services = Services(core, persistent_params=False)
    effects = inject(services, MOTOR, OFF, 1)
    assert acks(effects) == []  # the simulator's answer decides
    (fwd,) = [e.msg for e in effects if isinstance(e, ToSim)]
    assert (fwd.command, fwd.target_system, fwd.target_component) == (INJECT, 7, SIM_COMPONENT_ID)
    assert (fwd.param1, fwd.param2, fwd.param3) == (MOTOR, OFF, 1)
    again = inject(services, MOTOR, OFF, 2)
    assert acks(again) == [M.MAV_RESULT_TEMPORARILY_REJECTED]


# ---------------------------------------------------------------- through the process
def from_sim(msg: Any) -> Any:
    return make_codec(1, 1).parse_buffer(encode_frame(SIM, msg))[0]


def stack() -> tuple[Autopilot, KeptLink, KeptLink]:
    autopilot = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
    gcs, sim = KeptLink("gcs"), KeptLink("sim")
    autopilot.ground.add(gcs, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
    autopilot.sim.link = sim  # type: ignore[assignment]
    autopilot.core.state.sim_connected = True
    enable(autopilot.core)
    return autopilot, gcs, sim


def truth(autopilot: Autopilot, t_us: int) -> None:
    autopilot.sim.on_message(from_sim(M.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 498_000, 0, 0, 0, 0, 0, 0, 0, 0)))


def injection_acks(link: KeptLink) -> list[Any]:
    return [m for m in link.messages() if m.get_type() == "COMMAND_ACK" and m.command == INJECT]


@pytest.mark.parametrize("outcome", ["accepted", "unsupported", "silent"])
def test_the_simulators_answer_is_the_one_ack(outcome: str) -> None:
    autopilot, gcs, sim = stack()
    truth(autopilot, 1_000_000)
    effects = autopilot.services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, INJECT, 0, MOTOR, OFF, 1, 0, 0, 0, 0)))
    autopilot.apply(effects, gcs, None)
    forwarded = [m for m in make_codec(1, 25).parse_buffer(b"".join(sim.frames)) or ()
                 if m.get_type() == "COMMAND_LONG"]
    assert [m.command for m in forwarded] == [INJECT]
    assert injection_acks(gcs) == []
    t = 1_000_000
    if outcome == "silent":
        for _ in range(FAILURE_TIMEOUT_US // PERIOD_US + 2):
            t += PERIOD_US
            truth(autopilot, t)
        expected = M.MAV_RESULT_FAILED
    else:
        expected = M.MAV_RESULT_ACCEPTED if outcome == "accepted" else M.MAV_RESULT_UNSUPPORTED
        autopilot.sim.on_message(from_sim(M.MAVLink_command_ack_message(
            INJECT, expected, 0, 0, 1, 1)))
    for _ in range(3):
        t += PERIOD_US
        truth(autopilot, t)
    got = injection_acks(gcs)
    assert [a.result for a in got] == [expected]
    assert (got[0].target_system, got[0].target_component) == (255, 190)
    assert autopilot.core.pending_failure is None
    if outcome == "silent":
        said = [m.text for m in gcs.messages() if m.get_type() == "STATUSTEXT"]
        assert any(s.startswith("failure injection failed: no answer") for s in said)


def test_rotor_speeds_of_the_simulator_reach_the_ground_stations() -> None:
    autopilot, gcs, _ = stack()
    autopilot.sim.on_message(from_sim(M.MAVLink_named_value_float_message(
        1000, b"ROT1_RAD_S", 0.0)))
    got = [(m.name, m.value) for m in gcs.messages() if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert got == [("ROT1_RAD_S", 0.0)]


def test_baro_lost_altctl_falls_back_to_stabilized_with_a_text() -> None:
    """The autopilot's reaction to a baro OFF: the height estimate expires, ALTCTL leaves."""
    core = make_core()
    said = []
    t = core.now_us
    for i in range(300):
        t += PERIOD_US
        core.clock.set_us(t)  # type: ignore[attr-defined]
        core.state.sample = Sample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), t, t)
        core.state.sim_connected = True
        if i < 100:  # then the baro is OFF
            core.state.baro_height_m, core.state.baro_time_us = 10.0, t
        if i == 50:
            assert core.modes.request(FlightMode.ALTCTL, t, None, core.state.sample.q,
                                      height_valid=core.state.height_valid).accepted
        _, text = core.step()
        if text:
            said.append((i, text))
    assert core.mode is FlightMode.STABILIZED
    ((i, text),) = said
    assert text == "height estimate lost (no barometer data): STABILIZED"
    assert 100 < i <= 100 + 1.1e6 / PERIOD_US  # within the 1 s timeout (and a period)
