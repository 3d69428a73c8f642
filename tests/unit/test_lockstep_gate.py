"""The lockstep gate: its state machine, its command, and its wiring in the process.

The state machine (:class:`autopilot.services.lockstep_gate.LockstepGate`) is driven
directly; the command through :class:`~autopilot.services.commands.CommandService` with
decoded messages; the wiring through the autopilot's real objects
(:class:`autopilot.app.Autopilot`, not started: no sockets), fed the simulator's messages
as its session decodes them and answering on a transport double of a ground-station link.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest
from vehicle_core import KeptLink, from_gcs, make_core

from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.modes import FlightMode
from autopilot.services.commands import CommandService
from autopilot.services.effects import Reply, Text
from autopilot.services.lockstep_gate import LockstepGate, gate_of
from autopilot.streams import LinkKind, StreamTable
from gcs.client import GcsClient
from gcs.command_tools import do_set_mode_params
from mavlink_dialect import mavlink as M
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.statustext import StatusTextAssembler, statustext_messages
from mavlink_dialect.tlog import read_tlog

VEHICLE = load_vehicle()
PERIOD_US = round(VEHICLE.control_period_s * 1e6)
GCS = (255, 190)


# ----------------------------------------------------------------- the state machine
def joined(system_id: int = 255, component_id: int = 190) -> LockstepGate:
    gate = LockstepGate()
    assert gate.join(system_id, component_id, lockstep=True)[0] == M.MAV_RESULT_ACCEPTED
    return gate


def test_join_is_denied_in_real_time_and_held_by_one_station() -> None:
    gate = LockstepGate()
    result, text = gate.join(255, 190, lockstep=False)
    assert result == M.MAV_RESULT_DENIED and text is not None and "real time" in text
    assert gate.holder is None
    result, text = gate.join(255, 190, lockstep=True)
    assert result == M.MAV_RESULT_ACCEPTED and "255/190 joined" in (text or "")
    assert gate.join(255, 190, lockstep=True) == (M.MAV_RESULT_ACCEPTED, None)  # a retry
    result, text = gate.join(254, 190, lockstep=True)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and "held by 255/190" in (text or "")
    assert gate.leave(254, 190) == (M.MAV_RESULT_ACCEPTED, None)  # not joined: nothing
    assert gate.holder is not None and gate.holder.system_id == 255
    assert gate.leave(255, 190)[0] == M.MAV_RESULT_ACCEPTED and gate.holder is None
    assert gate.join(254, 190, lockstep=True)[0] == M.MAV_RESULT_ACCEPTED


def test_each_step_is_one_turn_held_until_answered() -> None:
    gate = joined()
    assert gate.period_arrives() == (None, False)  # no step since the join: nothing owed
    gate.stepped(1000)
    assert gate.holding
    assert gate.period_arrives() == (1000, True)  # the turn, once
    assert gate.period_arrives() == (None, True)  # the period's other messages: still held
    assert not gate.answer(254, 190, 1000)  # another station's answer changes nothing
    assert not gate.answer(255, 190, 999)  # an older time: not this step
    assert gate.holding
    assert gate.answer(255, 190, 1000)  # ends the hold
    assert gate.period_arrives() == (None, False)
    assert not gate.answer(255, 190, 1000)  # a duplicate: nothing more to end


def test_an_answer_ahead_lets_the_steps_it_covers_go_on() -> None:
    gate = joined()
    gate.stepped(1000)
    assert gate.answer(255, 190, 5000)  # "go on past 5000"
    for t in (2000, 3000, 5000):
        gate.stepped(t)
        assert gate.period_arrives() == (t, False)  # the turn is still given, not waited
    gate.stepped(6000)
    assert gate.period_arrives() == (6000, True)


def test_a_timeout_drops_only_a_holder_still_owing_that_step() -> None:
    released: list[int] = []
    gate = joined()
    gate.on_release = lambda: released.append(1)
    gate.stepped(1000)
    gate.period_arrives()
    gate.answer(255, 190, 1000)
    gate.stepped(2000)
    gate.period_arrives()
    assert gate.timed_out(1000) is None  # the timer of an answered step
    assert gate.holder is not None and not released
    holder = gate.timed_out(2000)
    assert holder is not None and (holder.system_id, holder.component_id) == GCS
    assert gate.holder is None and not gate.holding and released == [1]
    gate.stepped(3000)  # alone now: nothing owed, nothing held
    assert gate.period_arrives() == (None, False)


def test_a_new_simulator_connection_owes_nothing() -> None:
    gate = joined()
    gate.stepped(9_000_000)
    gate.answer(255, 190, 9_000_000)
    gate.restart()  # the new simulator's time starts again from 0
    gate.stepped(13158)
    assert gate.period_arrives() == (13158, True)  # the old answer covers none of it


def test_answers_count_only_from_the_holders_link() -> None:
    link_a, link_b = object(), object()
    gate = LockstepGate()
    gate.origin = (link_a, ("127.0.0.1", 14550))
    gate.join(255, 190, lockstep=True)
    gate.stepped(1000)
    assert not gate.answer(255, 190, 1000, (link_b, ("127.0.0.1", 14540)))
    assert gate.answer(255, 190, 1000, (link_a, ("127.0.0.1", 14550)))


# ----------------------------------------------------------------- the command
def command(*p: float) -> Any:
    params = (*p, *([0.0] * (7 - len(p))))
    return from_gcs(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_BA_GCS_LOCKSTEP, 0,
                                                   *params))


def ack(effects: list[Any]) -> int:
    acks = [e.msg for e in effects if isinstance(e, Reply) and e.msg.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == M.MAV_CMD_BA_GCS_LOCKSTEP, effects
    assert (acks[0].target_system, acks[0].target_component) == GCS
    return int(acks[0].result)


def test_the_command_joins_leaves_and_refuses_with_a_text() -> None:
    core = make_core()
    service = CommandService(core)
    effects = service.handle(command(1.0), None)
    assert ack(effects) == M.MAV_RESULT_ACCEPTED
    gate = gate_of(core)
    assert gate.holder is not None and (gate.holder.system_id, gate.holder.component_id) == GCS
    effects = service.handle(command(2.0), None)
    assert ack(effects) == M.MAV_RESULT_DENIED
    assert [e.text for e in effects if isinstance(e, Text)] == [
        "lockstep gate: param1 must be 1 (join) or 0 (leave)"]
    assert ack(service.handle(command(math.nan), None)) == M.MAV_RESULT_DENIED
    assert ack(service.handle(command(0.0), None)) == M.MAV_RESULT_ACCEPTED
    assert gate.holder is None
    core.lockstep = False  # a real-time autopilot
    effects = service.handle(command(1.0), None)
    assert ack(effects) == M.MAV_RESULT_DENIED and gate.holder is None
    texts = [e for e in effects if isinstance(e, Text)]
    assert len(texts) == 1 and texts[0].to_sender and "real time" in texts[0].text


# ----------------------------------------------------------------- in the process
SIM = make_codec(1, 25)


def sim_messages(k: int, events: tuple[Any, ...] = ()) -> list[Any]:
    """The simulator's write of period ``k``: its events, then its sample, as decoded."""
    t_us = k * PERIOD_US
    sample = (M.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 473977420, 85455940, 498000, 0, 0, 0,
        0, 0, 0, 0, 0),
        M.MAVLink_attitude_quaternion_message(t_us // 1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                              0.0))
    codec = make_codec(1, 1)
    return [codec.parse_buffer(encode_frame(SIM, m))[0] for m in (*events, *sample)]


class Station:
    """A ground station on a transport double of the autopilot's GCS link."""

    def __init__(self, autopilot: Autopilot) -> None:
        self.autopilot = autopilot
        self.link = KeptLink("gcs")
        autopilot.ground.add(self.link, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
        self.seen = 0

    def send(self, msg: Any) -> None:
        self.autopilot.on_gcs_message(from_gcs(msg), self.link, None)

    def new(self) -> list[Any]:
        """What the autopilot sent since the last call (in order)."""
        msgs = self.link.messages()
        out, self.seen = msgs[self.seen:], len(msgs)
        return out

    def answer(self, t_us: int) -> None:
        self.send(M.MAVLink_ba_lockstep_message(t_us, 1, 1))


def texts(msgs: list[Any]) -> list[str]:
    assembler = StatusTextAssembler()
    return [got[1] for m in msgs if m.get_type() == "STATUSTEXT"
            and (got := assembler.add(m)) is not None]


def kinds(msgs: list[Any]) -> list[str]:
    return [m.get_type() for m in msgs]


def stack(tmp_path: Path | None = None) -> tuple[Autopilot, Station, KeptLink]:
    autopilot = Autopilot(AutopilotConfig(vehicle=VEHICLE, lockstep=True))
    sim_link = KeptLink("sim")
    autopilot.sim.link = sim_link  # type: ignore[assignment]
    autopilot.core.state.sim_connected = True
    if tmp_path is not None:
        autopilot.flight_log.open(tmp_path, 0)
    return autopilot, Station(autopilot), sim_link


def feed(autopilot: Autopilot, msgs: list[Any]) -> None:
    for m in msgs:
        autopilot.sim.on_message(m)


async def test_a_step_waits_for_the_answer_and_the_release_comes_before_its_turn(
        tmp_path: Path) -> None:
    autopilot, station, _ = stack(tmp_path)
    feed(autopilot, sim_messages(0))  # a sample, then OFFBOARD (a setpoint streamed first)
    station.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 1 | 2 | 4, [1.0, 0, 0, 0],
                                                       0, 0, 0, 0.5))
    station.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                                *do_set_mode_params(FlightMode.OFFBOARD),
                                                0, 0, 0, 0))
    station.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_BA_GCS_LOCKSTEP, 0, 1, 0, 0,
                                                0, 0, 0, 0))
    assert [m.result for m in station.new() if m.get_type() == "COMMAND_ACK"] == [0, 0]
    assert autopilot.core.mode is FlightMode.OFFBOARD
    timing = autopilot.core.timing
    feed(autopilot, sim_messages(1))  # step 1 runs: nothing was owed
    steps = timing.count
    await asyncio.sleep(0)  # the step's telemetry leaves (as the process batches it)
    assert "BA_LOCKSTEP" not in kinds(station.new())
    released = statustext_messages(M.MAV_SEVERITY_INFO,
                                   f"sim: released at t={PERIOD_US / 1e6:.3f} s")
    feed(autopilot, sim_messages(2, tuple(released)))  # the answer to step 1, then period 2
    await asyncio.sleep(0)
    got = station.new()
    assert texts(got) == [f"sim: released at t={PERIOD_US / 1e6:.3f} s"]
    assert kinds(got)[-1] == "BA_LOCKSTEP" and got[-1].time_usec == PERIOD_US
    assert kinds(got).index("STATUSTEXT") < kinds(got).index("BA_LOCKSTEP")
    assert (got[-1].target_system, got[-1].target_component) == GCS
    assert timing.count == steps and autopilot.sim.gate.held == 2  # period 2 waits
    # what the station sends before its answer is in force at the next step
    q = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)
    station.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 1 | 2 | 4, list(q), 0, 0, 0,
                                                       0.5))
    assert tuple(autopilot.core.state.q_ref) != pytest.approx(q)  # no step ran yet
    station.answer(PERIOD_US - 1)  # an older time: still held
    assert timing.count == steps
    station.answer(PERIOD_US)
    assert timing.count == steps + 1 and autopilot.sim.gate.held == 0
    assert tuple(autopilot.core.state.q_ref) == pytest.approx(q)  # in force at step 2
    autopilot.flight_log.close()
    logged = [r.msg for r in read_tlog(next(tmp_path.glob("*.tlog")))]
    targets = [m.q for m in logged if m.get_type() == "ATTITUDE_TARGET"]
    assert len(targets) == 3 and tuple(targets[1]) == pytest.approx((1.0, 0, 0, 0))
    assert tuple(targets[2]) == pytest.approx(q, abs=1e-6)  # the held step flew it
    lockstep_frames = [m for m in logged if m.get_type() == "BA_LOCKSTEP"]
    assert [(m.get_srcSystem(), m.time_usec) for m in lockstep_frames] == [
        (1, PERIOD_US), (255, PERIOD_US - 1), (255, PERIOD_US)]  # both ways, in order


async def test_a_silent_holder_is_dropped_with_a_warning_and_the_vehicle_goes_on() -> None:
    autopilot, station, _ = stack()
    assert autopilot.core.params.set("COM_LS_GCS_T", 0.1).accepted
    station.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_BA_GCS_LOCKSTEP, 0, 1, 0, 0,
                                                0, 0, 0, 0))
    feed(autopilot, sim_messages(1))
    steps = autopilot.core.timing.count
    feed(autopilot, sim_messages(2))
    assert autopilot.sim.gate.held == 2
    for _ in range(500):  # the gate's one wall-clock wait: 0.1 s
        await asyncio.sleep(0.01)
        if autopilot.core.timing.count > steps:
            break
    assert autopilot.core.timing.count == steps + 1 and autopilot.sim.gate.held == 0
    assert texts(station.new())[-1] == ("lockstep gate: no answer from ground station "
                                         "255/190 in 0.1 s: dropped, the vehicle goes on")
    feed(autopilot, sim_messages(3))  # alone: no hold, no turn
    assert autopilot.core.timing.count == steps + 2
    await asyncio.sleep(0)
    assert "BA_LOCKSTEP" not in kinds(station.new())


async def test_a_leave_lets_the_held_period_go_on() -> None:
    autopilot, station, _ = stack()
    station.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_BA_GCS_LOCKSTEP, 0, 1, 0, 0,
                                                0, 0, 0, 0))
    feed(autopilot, sim_messages(1))
    feed(autopilot, sim_messages(2))
    assert autopilot.sim.gate.held == 2
    steps = autopilot.core.timing.count
    station.new()
    station.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_BA_GCS_LOCKSTEP, 0, 0, 0, 0,
                                                0, 0, 0, 0))
    await asyncio.sleep(0)
    got = station.new()
    assert texts(got)[-1] == "lockstep gate: 255/190 left"
    assert [m.result for m in got if m.get_type() == "COMMAND_ACK"] == [0]
    assert autopilot.core.timing.count == steps + 1 and autopilot.sim.gate.held == 0


# ----------------------------------------------------------------- the client
class StationLink(KeptLink):
    """The client's transport double: what the ground station sends, as system 255/190."""

    def __init__(self) -> None:
        super().__init__("gcs")
        self.codec = make_codec(*GCS)


def turn(t_us: int, target: tuple[int, int] = GCS) -> Any:
    return make_codec(*GCS).parse_buffer(encode_frame(
        make_codec(1, 1), M.MAVLink_ba_lockstep_message(t_us, *target)))[0]


def test_the_client_answers_each_turn_after_its_subscribers() -> None:
    client = GcsClient(("127.0.0.1", 0))
    link = client.link = StationLink()  # type: ignore[assignment]
    client.subscribe("BA_LOCKSTEP", lambda m: client.set_attitude_target((1.0, 0, 0, 0), 0.5))
    client._on_message(turn(1000), link, None)
    assert [m.get_type() for m in link.messages()] == ["SET_ATTITUDE_TARGET"]  # not joined
    client.answering_lockstep = True
    link.frames.clear()
    client._on_message(turn(2000), link, None)
    out = link.messages()
    assert [m.get_type() for m in out] == ["SET_ATTITUDE_TARGET", "BA_LOCKSTEP"]
    assert (out[1].time_usec, out[1].target_system, out[1].target_component) == (2000, 1, 1)
    assert out[1].get_srcSystem() == 255
    link.frames.clear()
    client._on_message(turn(3000, (254, 190)), link, None)  # another station's turn
    assert [m.get_type() for m in link.messages()] == ["SET_ATTITUDE_TARGET"]

    def broken(msg: Any) -> None:
        raise RuntimeError("a bug in a subscriber")

    client.subscribe("BA_LOCKSTEP", broken)
    link.frames.clear()
    with pytest.raises(RuntimeError):
        client._on_message(turn(4000), link, None)
    assert [m.get_type() for m in link.messages()] == ["SET_ATTITUDE_TARGET", "BA_LOCKSTEP"]
