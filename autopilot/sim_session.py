"""The simulator session: the TCP link to the simulator (PX4's port 4560) and its messages.

With :attr:`SimSession.shm` (``--sim shm:NAME``) the link is a
:class:`~mavlink_dialect.shm_link.ShmLink` to ``sitl serve --shm NAME`` instead: the same
frames through shared memory, the same session life below (retried until the simulator is
there, refused as over TCP, lost when the simulator's process ends).

- The connection is retried (every :data:`SIM_FIRST_RETRY_S` for the first
  :data:`SIM_FAST_RETRY_FOR_S` of an outage, then every :data:`SIM_RETRY_S`) until the
  simulator is there, and again after it closes.  A new connection restarts the
  lockstep clock (a new simulator may start its time from 0) and the stream schedules; the
  loop timing skips the one period across it (in lockstep; in real time that period is
  counted, as any stall).
- HIL_STATE_QUATERNION (the ground truth) gives the simulated time of the sample that
  follows it, the truth for telemetry on request, and the home position (the first one).
- ATTITUDE_QUATERNION is the AHRS sample: it runs one control step (``on_sample``).  Its
  simulated time is the preceding HIL_STATE_QUATERNION's when that is for this sample,
  else its own ``time_boot_ms``.
- HIL_SENSOR (the barometer, when ``fields_updated`` has ABS_PRESSURE) gives the baro
  height (:func:`autopilot.altitude.baro_height_m`) that the next control step's estimator
  uses; the simulator sends it before the ATTITUDE_QUATERNION of the same period.
- The reset (MAV_CMD_BA_SIM_RESET, forwarded by :mod:`autopilot.services.commands`): the
  simulator's COMMAND_ACK for it is awaited; ACCEPTED is passed on to the sender with the
  first ATTITUDE_QUATERNION after it (the new state is flying samples), a failure at once
  (with the simulator's STATUSTEXT, forwarded as any), and MAV_RESULT_FAILED when there is
  no answer within :data:`~autopilot.core.RESET_TIMEOUT_US` of autopilot time or the link
  closes.  The final COMMAND_ACK goes to every ground station (targeted at the sender, as
  COMMAND_ACK's target fields say) and into the flight log, with the forwarded command and
  the simulator's ACK.
- The setup (MAV_CMD_BA_SIM_SETUP, forwarded by :mod:`autopilot.services.commands`): the
  simulator's COMMAND_ACK for it is the one final ACK to the sender (every ground station),
  FAILED after :data:`~autopilot.core.RESET_TIMEOUT_US` without one or when the link closes.
- Failure injection (MAV_CMD_INJECT_FAILURE, :mod:`autopilot.services.failure_injection`):
  the simulator's COMMAND_ACK for it is the one final ACK to the sender (every ground
  station), FAILED after 5 s without one or when the link closes.
- A STATUSTEXT of the simulator is forwarded to the ground stations, and its rotor speeds
  (NAMED_VALUE_FLOAT ``ROT1_RAD_S`` ..) where the NAMED_VALUE_FLOAT stream is on; each
  whole report of them is kept (:class:`~autopilot.state.RotorSpeeds`) for ESC_STATUS and
  ESC_INFO.
- A simulator that refuses us (it already serves an autopilot: its STATUSTEXT, then the
  close) is said once (logged, and its STATUSTEXT forwarded) and retried every
  :data:`SIM_REFUSED_RETRY_S`, silently, until it accepts.
- While a ground station is in the lockstep gate (:mod:`autopilot.gcs_lockstep`), the
  simulator's next period is held, in order, until that station answered the last step.
Every message is logged once the clock has its time.  In real time the garbage collector
runs after a control step, once its answer and telemetry are out
(:data:`~mavlink_dialect.event_loop.QUIET_GC`), not in the middle of the next sample.
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

from autopilot.altitude import baro_height_m
from autopilot.clock import SampleClock
from autopilot.core import FlightCore
from autopilot.flight_log import FlightLog
from autopilot.gcs_lockstep import GcsLockstep
from autopilot.ground_stations import GroundStations
from autopilot.services import failure_injection
from autopilot.state import Sample
from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.constants import HIL_LOCKSTEP_FLAG
from mavlink_dialect.event_loop import QUIET_GC
from mavlink_dialect.fields import text_of
from mavlink_dialect.links import Address, Link, TcpLink
from mavlink_dialect.reply_spin import SPIN_S as REPLY_SPIN_S
from mavlink_dialect.shm_link import SPIN_S, ShmLink
from mavlink_dialect.shm_segment import connect_socket
from mavlink_dialect.statustext import StatusTextAssembler

log = logging.getLogger("autopilot")
SIM_RETRY_S = 0.2
SIM_FIRST_RETRY_S = 0.01
"""An outage is retried every 10 ms for its first :data:`SIM_FAST_RETRY_FOR_S`, then every
:data:`SIM_RETRY_S`: the simulator a stack starts beside it listens within a fraction of a
second, and the autopilot connects within 10 ms of it (a refused connect on 127.0.0.1
costs about 30 us of CPU)."""
SIM_FAST_RETRY_FOR_S = 3.0
"""How long (s of wall time) an outage is retried every :data:`SIM_FIRST_RETRY_S`."""
#: After the simulator refused us (it serves another autopilot), retry this much slower (s).
SIM_REFUSED_RETRY_S = 2.0
#: The simulator's STATUSTEXT on a refused connection (sitl.server.REFUSED_TEXT).
SIM_REFUSED_TEXT = "already serving an autopilot"
_ACTUATORS = fastcodec.payload_packer("HIL_ACTUATOR_CONTROLS")  # packed once per step
_ZERO12 = (0.0,) * 12


def _status(text: str) -> bool:
    """A status line on stderr (``autopilot: ...``); returns True (also when stderr is gone)."""
    try:
        print(f"autopilot: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):  # a closed stderr must not stop the session
        pass
    return True


class SimSession:
    """The link to the simulator of one vehicle."""

    def __init__(self, core: FlightCore, address: Address, flight_log: FlightLog,
                 ground: GroundStations, on_sample: Callable[[], None], *,
                 shm: str | None = None) -> None:
        self.core = core
        self.address = address
        self.flight_log = flight_log
        self.ground = ground
        self.on_sample = on_sample
        self.shm = shm
        """``--sim shm:NAME``: the segment NAME of ``sitl serve --shm NAME``, not TCP."""
        self.link: TcpLink | ShmLink | None = None
        self._sim_time_us = 0
        self._texts = StatusTextAssembler()  # the simulator's warnings, whole, on stderr
        self._refused_now = False  # this connection was refused by the simulator
        self._refusals = 0  # consecutive refused connections (said once, at the first)
        # the lockstep gate: a joined ground station's turn between two control steps
        self.gate = GcsLockstep(core, ground, flight_log, self.on_message)
        self._collect_soon: Callable[[], Any] | None = None
        """Real time: schedules the quiet collection after the step's own callbacks."""

    def send(self, msg: Any) -> bool:
        """Send a message to the simulator and log it; False when it is not connected."""
        link = self.link
        if link is None or not link.connected:
            return False
        frame = link.encode(msg)
        link.send_bytes(frame)
        self.flight_log.write(self.core.now_us, frame)
        return True

    def send_actuators(self, commands: tuple[float, float, float, float],
                       sim_time_us: int) -> None:
        """HIL_ACTUATOR_CONTROLS: motor commands 0..1, the armed bit, lockstep in ``flags``."""
        link = self.link
        if link is None:
            return
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.core.state.armed:
            mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        msg = _ACTUATORS(sim_time_us, [*commands, *_ZERO12], mode,
                         HIL_LOCKSTEP_FLAG if self.core.lockstep else 0)
        frame = link.encode(msg)
        link.send_bytes(frame)
        self.flight_log.write(self.core.now_us, frame)

    @property
    def where(self) -> str:
        """The simulator's endpoint, as the status lines say it."""
        return f"shm:{self.shm}" if self.shm is not None else \
            f"tcp:{self.address[0]}:{self.address[1]}"

    async def _open(self) -> TcpLink | ShmLink:
        """One connection to the simulator (OSError when it is not there)."""
        core = self.core
        loop = asyncio.get_running_loop()
        # on_open: the simulator's first sample may arrive before this task resumes.
        if self.shm is not None:
            name = self.shm
            _, shm_link = await loop.create_unix_connection(
                lambda: ShmLink("sim", core.system_id, core.component_id,
                                self._on_link_message, on_open=self._connected, shm=name,
                                role="autopilot", spin_s=SPIN_S if core.lockstep else 0.0),
                sock=connect_socket(name))
            return shm_link
        _, link = await loop.create_connection(
            lambda: TcpLink("sim", core.system_id, core.component_id,
                            self._on_link_message, on_open=self._connected,
                            reply_spin_s=REPLY_SPIN_S if core.lockstep else 0.0),
            *self.address)
        return link

    async def run(self, stopping: asyncio.Event) -> None:
        """Connect, serve until the link closes, and again, until ``stopping`` is set."""
        quiet = not self.core.lockstep  # real time: collections between two steps
        if quiet:
            QUIET_GC.start()
            # after the callbacks the step queued (the ground links' batched telemetry)
            self._collect_soon = partial(asyncio.get_running_loop().call_soon,
                                         QUIET_GC.collect)
        try:
            await self._serve(stopping)
        finally:
            if quiet:
                self._collect_soon = None
                QUIET_GC.stop()

    async def _serve(self, stopping: asyncio.Event) -> None:
        core = self.core
        where = self.where
        waiting, outage_s = False, None
        while not stopping.is_set():
            try:
                link = await self._open()
            except OSError:
                if not waiting:  # once per outage, on stderr whatever the log level
                    waiting = _status(f"waiting for the simulator at {where}")
                now = time.monotonic()
                outage_s = now if outage_s is None else outage_s
                fast = now - outage_s < SIM_FAST_RETRY_FOR_S
                await asyncio.sleep(SIM_FIRST_RETRY_S if fast else SIM_RETRY_S)
                continue
            waiting, outage_s = False, None
            if not self._refusals:
                _status(f"connected to the simulator at {where}")
            await link.wait_closed()
            self.link = None
            core.state.sim_connected = False
            attach_error = getattr(link, "attach_error", None)
            if attach_error is not None:  # the segment cannot be mapped: as a refusal
                self._refusals += 1
                if self._refusals == 1:
                    _status(f"{attach_error}; retrying every {SIM_REFUSED_RETRY_S:g} s")
                await asyncio.sleep(SIM_REFUSED_RETRY_S)
                continue
            if self._refused_now:
                self._refusals += 1
                if self._refusals == 1:
                    log.error("simulator %s refused this autopilot: it already serves "
                              "one; retrying every %g s", where, SIM_REFUSED_RETRY_S)
                await asyncio.sleep(SIM_REFUSED_RETRY_S)
                continue
            self._refusals = 0
            self.finish_reset(mavlink.MAV_RESULT_FAILED, "reset failed: simulator link lost")
            self.finish_setup(mavlink.MAV_RESULT_FAILED, "setup failed: simulator link lost")
            if core.pending_failure is not None:
                self.ground.statustext(mavlink.MAV_SEVERITY_WARNING,
                                       "failure injection failed: simulator link lost")
                self.ground.broadcast(failure_injection.finish(core, mavlink.MAV_RESULT_FAILED))
            _status(f"lost the simulator at {where}")
            await asyncio.sleep(SIM_RETRY_S)

    def close(self) -> None:
        """Close the link to the simulator."""
        if self.link is not None:
            if isinstance(self.link, ShmLink):
                _status(f"{self.where}: {self.link.stats()}")
            self.link.close()

    def _connected(self, link: TcpLink | ShmLink) -> None:
        core = self.core
        self.link = link
        self._refused_now = False
        core.state.sim_connected = True
        if isinstance(core.clock, SampleClock):  # its time may start again from 0
            core.timing.skip_period()
            core.clock.reset()
            core.forget_times()  # every time of the old clock
            self._sim_time_us = 0
            self.ground.restart_streams()
        self.gate.restart()  # what the old link sent is not flown

    def _on_link_message(self, msg: Any, link: Link, peer: Address | None) -> None:
        self.on_message(msg)

    def finish_reset(self, result: int, text: str | None = None) -> None:
        """The one COMMAND_ACK of a pending reset, to every ground station (and the log)."""
        self._finish("pending_reset", result, text)

    def finish_setup(self, result: int, text: str | None = None) -> None:
        """The one COMMAND_ACK of a pending setup, to every ground station (and the log)."""
        self._finish("pending_setup", result, text)

    def _finish(self, slot: str, result: int, text: str | None) -> None:
        pending = getattr(self.core, slot)
        if pending is None:
            return
        setattr(self.core, slot, None)
        if text:
            self.ground.statustext(mavlink.MAV_SEVERITY_WARNING, text)
        self.ground.broadcast(mavlink.MAVLink_command_ack_message(
            pending.command, result, 0, 0, *pending.requester))

    def _setup_progress(self, msg: Any, kind: str) -> None:
        pending = self.core.pending_setup
        if pending is None:
            return
        if kind == "COMMAND_ACK" and msg.command == pending.command:
            self.finish_setup(msg.result)
        elif self.core.now_us > pending.deadline_us:
            self.finish_setup(mavlink.MAV_RESULT_FAILED,
                              "setup failed: no answer from the simulator in 5 s")

    def _reset_progress(self, msg: Any, kind: str) -> None:
        pending = self.core.pending_reset
        if pending is None:
            return
        if kind == "COMMAND_ACK" and msg.command == pending.command:
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                pending.sim_accepted = True
                self.core.reset_estimates()  # what follows is the new state's
            else:
                self.finish_reset(msg.result)
        elif kind == "ATTITUDE_QUATERNION" and pending.sim_accepted:
            self.finish_reset(mavlink.MAV_RESULT_ACCEPTED)
        elif self.core.now_us > pending.deadline_us:
            self.finish_reset(mavlink.MAV_RESULT_FAILED,
                              "reset failed: no answer from the simulator in 5 s")

    def on_message(self, msg: Any) -> None:
        """Handle one message from the simulator."""
        if self.gate.hold(msg):  # the lockstep gate: until the ground station's answer
            return
        core, st = self.core, self.core.state
        clock = core.clock if isinstance(core.clock, SampleClock) else None
        kind = msg.get_type()
        core.sim_system_id = msg.get_srcSystem()
        answer = failure_injection.sim_answer(core, msg)
        if answer is not None:
            if answer[1]:
                self.ground.statustext(mavlink.MAV_SEVERITY_WARNING, answer[1])
            self.ground.broadcast(answer[0])
        self._setup_progress(msg, kind)
        if kind == "HIL_SENSOR":
            self.flight_log.write(core.now_us, msg.get_msgbuf())
            if msg.fields_updated & mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE:
                height = baro_height_m(msg.abs_pressure)
                if height is not None:
                    st.baro_height_m, st.baro_time_us = height, int(msg.time_usec)
            return
        if kind == "HIL_STATE_QUATERNION":
            self._sim_time_us = msg.time_usec
            if clock is not None:
                clock.set_us(msg.time_usec)
            self.flight_log.write(core.now_us, msg.get_msgbuf())
            st.truth = msg
            if st.home is None:
                st.home = (msg.lat, msg.lon, msg.alt)
        elif kind == "ATTITUDE_QUATERNION":
            sim_us = self._sim_time_us
            if (sim_us // 1000) % 2**32 != msg.time_boot_ms:  # no HIL_STATE for this sample
                sim_us = msg.time_boot_ms * 1000
            if clock is not None:
                clock.set_us(sim_us)
            self.flight_log.write(core.now_us, msg.get_msgbuf())
            st.sample = Sample((msg.q1, msg.q2, msg.q3, msg.q4),
                               (msg.rollspeed, msg.pitchspeed, msg.yawspeed), sim_us,
                               core.now_us)
            if st.fault_watchdog:
                st.fault_watchdog = False
                self.ground.statustext(mavlink.MAV_SEVERITY_NOTICE, "AHRS: samples resumed")
            self._reset_progress(msg, kind)
            self.on_sample()
            self.gate.stepped(sim_us)  # owed to a joined ground station
            if self._collect_soon is not None:  # real time: a collection due runs next
                self._collect_soon()
        else:
            self.flight_log.write(core.now_us, msg.get_msgbuf())
            self._reset_progress(msg, kind)
            if kind == "STATUSTEXT":
                if SIM_REFUSED_TEXT in text_of(msg.text):
                    self._refused_now = True
                    if self._refusals:
                        return  # the ground stations were told at the first refusal
                whole = self._texts.add(msg)
                if whole is not None and whole[0] <= mavlink.MAV_SEVERITY_WARNING:
                    log.warning("simulator: %s", whole[1])  # said where we run too
                self.ground.broadcast(msg, mavlink.MAVLINK_MSG_ID_STATUSTEXT)
            elif kind == "NAMED_VALUE_FLOAT":  # the rotor speeds: ESC telemetry, forwarded
                st.rotors.take(text_of(msg.name), msg.time_boot_ms, msg.value, core.now_us)
                self.ground.broadcast(msg, mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
