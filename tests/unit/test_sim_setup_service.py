"""MAV_CMD_BA_SIM_SETUP in the autopilot: checked, forwarded, the simulator's ACK relayed once."""

from __future__ import annotations

import math
from typing import Any

import pytest
from test_failure_injection_service import PERIOD_US, from_sim, stack, truth
from vehicle_core import from_gcs, make_core

from autopilot.core import RESET_TIMEOUT_US
from autopilot.services import Services
from autopilot.services.effects import Reply, Text, ToSim
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.links import make_codec

SETUP = M.MAV_CMD_BA_SIM_SETUP
NAN = math.nan


def setup(*p: float) -> Any:
    params = [*p, *[NAN] * 7][:7]
    return from_gcs(M.MAVLink_command_long_message(1, 1, SETUP, 0, *params))


def acks(effects: list[Any]) -> list[int]:
    return [e.msg.result for e in effects if isinstance(e, Reply)
            and e.msg.get_type() == "COMMAND_ACK" and e.msg.command == SETUP]


def test_refusals_name_the_param_and_send_nothing_to_the_simulator() -> None:
    core = make_core()
    services = Services(core, persistent_params=False)
    effects = services.handle(setup(7, 0))
    assert acks(effects) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert [e.text for e in effects if isinstance(e, Text)] == [
        "setup refused: no simulator link"]
    core.state.sim_connected = True
    effects = services.handle(setup(7, 0, 0.5))
    assert acks(effects) == [M.MAV_RESULT_DENIED]
    (text,) = [e.text for e in effects if isinstance(e, Text)]
    assert text == "setup refused: param3 (noise) must be 0 (off) or 1 (on), got 0.5 " \
        "(NaN keeps a value)"
    assert not any(isinstance(e, ToSim) for e in effects) and core.pending_setup is None


def test_forwarded_as_is_one_at_a_time() -> None:
    core = make_core()
    core.state.sim_connected, core.sim_system_id = True, 3
    services = Services(core, persistent_params=False)
    effects = services.handle(setup(7, 0, 1, 0, 250, 250, 250))
    assert acks(effects) == []
    (fwd,) = [e.msg for e in effects if isinstance(e, ToSim)]
    assert (fwd.command, fwd.target_system, fwd.target_component) == (SETUP, 3, SIM_COMPONENT_ID)
    assert (fwd.param1, fwd.param3, fwd.param7) == (7, 1, 250)
    assert acks(services.handle(setup(1))) == [M.MAV_RESULT_TEMPORARILY_REJECTED]


@pytest.mark.parametrize("outcome", ["accepted", "denied", "silent"])
def test_the_simulators_answer_is_the_one_ack(outcome: str) -> None:
    autopilot, gcs, sim = stack()
    truth(autopilot, 1_000_000)
    autopilot.apply(autopilot.services.handle(setup(7, 0, 1, 1)), gcs, None)
    forwarded = [m for m in make_codec(1, 25).parse_buffer(b"".join(sim.frames)) or ()
                 if m.get_type() == "COMMAND_LONG"]
    assert [m.command for m in forwarded] == [SETUP]
    t = 1_000_000
    if outcome == "silent":
        for _ in range(RESET_TIMEOUT_US // PERIOD_US + 2):
            t += PERIOD_US
            truth(autopilot, t)
        expected = M.MAV_RESULT_FAILED
    else:
        expected = M.MAV_RESULT_ACCEPTED if outcome == "accepted" else M.MAV_RESULT_DENIED
        autopilot.sim.on_message(from_sim(M.MAVLink_command_ack_message(
            SETUP, expected, 0, 0, 1, 1)))
    for _ in range(3):
        t += PERIOD_US
        truth(autopilot, t)
    got = [m for m in gcs.messages() if m.get_type() == "COMMAND_ACK" and m.command == SETUP]
    assert [a.result for a in got] == [expected]
    assert (got[0].target_system, got[0].target_component) == (255, 190)
    assert autopilot.core.pending_setup is None
    if outcome == "silent":
        said = [m.text for m in gcs.messages() if m.get_type() == "STATUSTEXT"]
        assert any(s.startswith("setup failed: no answer") for s in said)
