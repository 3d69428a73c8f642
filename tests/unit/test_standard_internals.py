"""The law's internals on standard messages (issue 12 item 4): NAMED_VALUE_FLOAT, DEBUG_VECT."""

from __future__ import annotations

import pytest
from vehicle_core import from_gcs, make_core, with_sample

from autopilot.core import FlightCore
from autopilot.quaternion import from_euler_deg
from autopilot.services.commands import CommandService
from autopilot.state import Sample
from autopilot.streams import StreamTable
from autopilot.telemetry import DEBUG_VECTS, NAMED_VALUES
from autopilot.telemetry_source import build, controller_status
from mavlink_dialect import mavlink as M

pytestmark = pytest.mark.unit
NVF, DV = M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, M.MAVLINK_MSG_ID_DEBUG_VECT


def stepped_core() -> FlightCore:
    core = make_core()
    with_sample(core)
    q = tuple(from_euler_deg((60.0, -40.0, 30.0)))
    core.state.sample = Sample(q, (6.0, -6.0, 6.0), core.now_us, core.now_us)  # saturates
    core.step()
    return core


def test_names_fit_mavlink() -> None:
    for name in (*NAMED_VALUES, *DEBUG_VECTS):
        assert len(name) <= 10 and name.isascii()
    assert len(set(NAMED_VALUES + DEBUG_VECTS)) == len(NAMED_VALUES) + len(DEBUG_VECTS)


def test_nothing_before_a_control_step() -> None:
    core = make_core()
    assert build(core, NVF) is None and build(core, DV) is None
    with_sample(core)
    assert build(core, NVF) is None and build(core, DV) is None  # no law output yet


def test_named_values_and_vectors_carry_the_controller_status() -> None:
    core = stepped_core()
    status = controller_status(core)
    values = {m.name: m.value for m in build(core, NVF)}
    assert list(values) == list(NAMED_VALUES)
    assert values["BA_W"] == pytest.approx(status.lyapunov_w, rel=1e-6)
    assert values["BA_SAT"] == status.saturated and status.saturated != 0
    assert values["BA_FAULT"] == status.fault
    assert values["BA_KAPPA"] == pytest.approx(core.law.gains.kappa, rel=1e-6)
    vectors = {m.name: (m.x, m.y, m.z) for m in build(core, DV)}
    assert list(vectors) == list(DEBUG_VECTS)
    assert vectors["BA_GAMMA"] == pytest.approx(list(status.gamma_nm), rel=1e-6)
    assert vectors["BA_GUNSAT"] == pytest.approx(list(status.gamma_unsat_nm), rel=1e-6)
    gmax = core.law.gains.gamma_max_nm
    assert all(abs(vectors["BA_GAMMA"][i]) <= gmax[i] * (1 + 1e-6) for i in range(3))
    assert any(abs(vectors["BA_GUNSAT"][i]) > gmax[i] for i in range(3))
    for m in build(core, DV):  # every message packs (MAVLink 2)
        assert m.pack(M.MAVLink(None, 1, 1))


def test_request_message_answers_every_name() -> None:
    core = stepped_core()
    service = CommandService(core)
    for msg_id, names in ((NVF, NAMED_VALUES), (DV, DEBUG_VECTS)):
        cmd = from_gcs(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                      float(msg_id), 0, 0, 0, 0, 0, 0))
        effects = service.handle(cmd, None)
        assert effects[0].msg.get_type() == "COMMAND_ACK"
        assert effects[0].msg.result == M.MAV_RESULT_ACCEPTED
        assert [e.msg.name for e in effects[1:]] == list(names)


@pytest.mark.parametrize(("kind", "hz"), [("normal", 1.0), ("onboard", 10.0)])
def test_streamed_at_px4_debug_rates_and_changeable(kind: str, hz: float) -> None:
    table = StreamTable(kind, loop_period_us=13_158)
    for msg_id in (NVF, DV):
        assert table.interval_us(msg_id) == round(1e6 / hz)
        assert table.set_interval(msg_id, 50_000.0) == M.MAV_RESULT_ACCEPTED
        assert table.interval_us(msg_id) == 50_000
        assert table.set_interval(msg_id, -1.0) == M.MAV_RESULT_ACCEPTED
        assert not table.due(msg_id, 10**6)
