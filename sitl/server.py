"""``sitl serve``: the simulated quadrotor as a MAVLink HIL peer over TCP, as PX4's SITL does.

The autopilot connects to ``tcp:HOST:PORT`` (default 127.0.0.1:4560).  One autopilot at a
time, and the first one keeps the motors: a second connection is refused, with the
STATUSTEXT ERROR :data:`REFUSED_TEXT` before the close, and one line on stderr (at most one
per :data:`REFUSAL_LOG_INTERVAL_S`, with the count of those not printed).  A connection that
arrives while the current one is closing (an autopilot killed and restarted) is given a
moment, :data:`TAKEOVER_GRACE_S`, for that close to be seen, and then served.
``--takeover``: a new connection replaces the current one (which is closed).

We send as system ``--system-id``, component
:data:`~mavlink_dialect.constants.SIM_COMPONENT_ID` (25, ``MAV_COMP_ID_USER1``).  Each control
period ``k`` (``T = vehicle.control_period_s``, 1/76 s) one write carries the
events, the ``HIL_SENSOR`` (barometer) when a sample is due, and the
``HIL_STATE_QUATERNION`` and ``ATTITUDE_QUATERNION`` of sample ``k``
(:mod:`sitl.hil_messages`); what the simulator does with ``HIL_ACTUATOR_CONTROLS``,
``BA_DISTURBANCE`` and ``COMMAND_LONG`` (``MAV_CMD_BA_SIM_RESET``), the hold until armed
and the ground are in :mod:`sitl.sim_core`.  A reset is answered in one write: its
``COMMAND_ACK`` and ``STATUSTEXT``, then the new period's sample (in lockstep the one
awaiting an answer).

Timing.  ``--lockstep``: after sample ``k`` the simulator waits (forever) for the
``HIL_ACTUATOR_CONTROLS`` with ``time_usec == t_k`` (others are counted stale and ignored),
advances one period with it and sends sample ``k + 1``; on a new connection sample ``k`` is
sent again.  A period that sent no AHRS sample (a failure injected, :mod:`sitl.failures`)
awaits no answer: it is advanced after one period of wall time (``T / speed``).
Real time: the clock starts at the first connection; deadline
``start + n T / speed`` (``time.monotonic()``, no drift); each tick advances one period with the
latest command (zero-order hold) and sends the sample.  When late, the due periods are run
back to back, at most :data:`MAX_BURST` per wake-up; beyond that the clock is re-anchored
and the periods skipped are counted as slipped (simulated time then lags wall time).  The
simulation keeps running in real time while no autopilot is connected.

``--shm NAME`` (:mod:`mavlink_dialect.shm_link`): instead of TCP, the same frames through
shared memory, ``/dev/shm/NAME``, made here and removed at the exit (SIGINT, SIGTERM,
``--duration``); one left by a simulator that was killed is taken over (said on stderr); a
NAME another live simulator serves is an error.  The autopilot runs ``--sim shm:NAME``.
One autopilot at a time as over TCP (a second is refused with :data:`REFUSED_TEXT`);
``--takeover`` is for TCP only (each ring has one writer).  Lockstep is what it is for (each
side spins :data:`~mavlink_dialect.shm_link.SPIN_S` for the other's answer); in real time
the same, without the spin.

Structure: :class:`~sitl.sim_core.SimCore` holds the state machine and the plant with no
clock and no I/O; :class:`Server` only wires the socket, the timer and the signals to it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Sequence
from typing import Any, TextIO

from airframe.vehicle import Vehicle
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HIL_LOCKSTEP_FLAG, SIM_COMPONENT_ID
from mavlink_dialect.event_loop import run
from mavlink_dialect.links import Address, TcpLink
from mavlink_dialect.reply_spin import SPIN_S as REPLY_SPIN_S
from mavlink_dialect.shm_link import SPIN_S, ShmLink
from mavlink_dialect.shm_segment import ShmSegment, listen_socket
from mavlink_dialect.statustext import statustext_messages
from sitl.sim_core import ServeConfig, SimCore

#: Real time: most periods run back to back on one late wake-up.
MAX_BURST = 4
#: Real time: a sample is dropped while this much is still unsent to the peer (bytes).
WRITE_BUFFER_LIMIT_B = 1 << 20
#: What a refused second connection is told (STATUSTEXT ERROR) before it is closed.
REFUSED_TEXT = "sim: already serving an autopilot; refused"
#: A new connection waits this long for the current one's close to be seen (s).
TAKEOVER_GRACE_S = 0.05
#: At most one 'refused' line on stderr per this interval (s).
REFUSAL_LOG_INTERVAL_S = 1.0


IDLE_HELD_AFTER_S = 1.0
"""Lockstep: a vehicle held (after a start or a reset, not armed yet) with nothing from the
autopilot but its per-period commands for this long (s of wall time) has its periods run at
real time (``T / speed``), not as fast as the machine can: an idle stack between the
flights of a test session does not burn a core.  The first command that is not a period's
answer (a reset, a setup, a disturbance) brings back full speed; arming releases the
vehicle, and the flight is flown as fast as ever.  Simulated time, and so every flight,
is the same either way: only wall time differs."""


def clock_mismatch(lockstep: bool) -> str:
    """What the simulator says when its autopilot runs the other clock."""
    if lockstep:
        return ("sim: this simulator runs in lockstep but the autopilot does not (start it "
                "with --lockstep): each period waits for its answer")
    return ("sim: the autopilot runs in lockstep but this simulator runs in real time (start "
            "sitl serve --lockstep): its clock jumps with the samples")


class Server:
    """Wires a listener, the real-time timer and SIGINT/SIGTERM to a :class:`SimCore`.

    The listener is TCP, or with ``shm`` the shared-memory segment and its control socket.
    """

    def __init__(self, core: SimCore, config: ServeConfig, *, log: TextIO = sys.stderr,
                 shm: str | None = None) -> None:
        self.core = core
        self.config = config
        self.log = log
        self.shm = shm
        """``--shm NAME``: serve over shared memory (:mod:`mavlink_dialect.shm_link`), not TCP."""
        self.segment: ShmSegment | None = None
        self.link: TcpLink | ShmLink | None = None
        self.connections = 0
        self.refused = 0
        self._refusals_unlogged = 0
        self._refusal_logged_s = -math.inf
        self._pending: set[asyncio.Task[None]] = set()
        self.dropped = 0
        self.late_ticks = 0
        self.slipped = 0
        self._stop: asyncio.Event | None = None
        self._connected: asyncio.Event | None = None
        self._silent: asyncio.TimerHandle | None = None  # lockstep: a period with no AHRS
        self._clock_said = False
        self.exit_code = 0
        self._active_s = time.monotonic()
        """When the autopilot last sent more than its per-period command (a reset, a setup, a
        disturbance): the wall clock, for :data:`IDLE_HELD_AFTER_S`."""
        self._idle: asyncio.TimerHandle | None = None  # lockstep: a held, idle period waiting

    async def run(self, stop: asyncio.Event | None = None) -> int:
        """Listen, serve until a signal or ``--duration``, close; returns the exit code.

        ``stop`` given (a vehicle of :mod:`sitl.fleet_server`): the caller owns the signals
        and the real-time ticks and sets ``stop``; the lines name the system id.
        """
        loop = asyncio.get_running_loop()
        self._stop, self._connected = stop or asyncio.Event(), asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM) if stop is None else ():
            loop.add_signal_handler(sig, self._stop.set)
        server, where = await self._listen(loop)
        which = "" if stop is None else f"system {self.config.system_id} "
        print(f"sitl serve: {which}listening on {where}", flush=True)
        ticker = None if self.config.lockstep or stop is not None \
            else asyncio.create_task(self._realtime())
        try:
            await self._stop.wait()
        finally:
            server.close()
            for task in list(self._pending):
                task.cancel()
            if self._silent is not None:
                self._silent.cancel()
            if self._idle is not None:  # no period after the stop
                self._idle.cancel()
                self._idle = None
            if ticker is not None:
                ticker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await ticker
            link = self.link
            if link is not None:
                link.close()  # sends what is buffered first
                try:
                    await asyncio.wait_for(link.wait_closed(), 1.0)
                except TimeoutError:
                    link.abort()
            await server.wait_closed()
            self.close_segment()
        c, p = self.core, self.core.plant
        print(f"sitl serve: {which}stopped at t={p.t_s:.3f} s after {p.k} periods: "
              f"{self.connections} connections, {self.refused} refused, "
              f"{c.stale} stale commands, "
              f"{self.late_ticks} late ticks, {self.slipped} periods slipped, "
              f"{self.dropped} samples dropped", file=self.log, flush=True)
        return self.exit_code

    async def _listen(self, loop: asyncio.AbstractEventLoop) -> tuple[asyncio.Server, str]:
        """The TCP listener, or with ``shm`` the segment and its control socket."""
        if self.shm is None:
            server = await loop.create_server(self._make_link, self.config.host,
                                              self.config.port)
            host, port = server.sockets[0].getsockname()[:2]
            return server, f"tcp:{host}:{port}"
        sock = listen_socket(self.shm)  # first: proves no live simulator has the name
        try:
            self.segment = ShmSegment.create(self.shm, on_stale=lambda text: print(
                f"sitl serve: {text}", file=self.log, flush=True))
            server = await loop.create_unix_server(self._make_shm_link, sock=sock)
        except BaseException:
            sock.close()
            self.close_segment()
            raise
        return server, f"shm:{self.shm}"

    def close_segment(self) -> None:
        """Unmap and remove the shared-memory segment (at the exit; again is fine)."""
        segment, self.segment = self.segment, None
        if segment is not None:
            segment.unlink()
            segment.close()

    def _make_shm_link(self) -> ShmLink:
        return ShmLink("autopilot", self.config.system_id, SIM_COMPONENT_ID,
                       self._on_link_message, self._on_link_closed, self._on_link_open,
                       shm=self.shm or "", role="sim", segment=self.segment,
                       spin_s=SPIN_S if self.config.lockstep else 0.0)

    def _make_link(self) -> TcpLink:
        # the reply spin in lockstep only: a real-time burst (catching up) must not spin
        return TcpLink("autopilot", self.config.system_id, SIM_COMPONENT_ID,
                       self._on_link_message, self._on_link_closed, self._on_link_open,
                       reply_spin_s=REPLY_SPIN_S if self.config.lockstep else 0.0)

    def _on_link_open(self, link: TcpLink) -> None:
        if self.link is None or self.config.takeover:
            self._serve(link)
        else:  # decided once the current link's close, if on its way, has been seen
            task = asyncio.get_running_loop().create_task(self._arbitrate(link))
            self._pending.add(task)
            task.add_done_callback(self._pending.discard)

    async def _arbitrate(self, link: TcpLink) -> None:
        """Serve ``link`` if the current connection has closed meanwhile, else refuse it."""
        await asyncio.sleep(TAKEOVER_GRACE_S)
        for _ in range(3):  # a close read in the last wake-up is delivered in the next ones
            await asyncio.sleep(0)
        if not link.connected:
            return
        if self.link is None or not self.link.connected:
            self._serve(link)
        else:
            self._refuse(link)

    def _refuse(self, link: TcpLink) -> None:
        """Tell ``link`` it is refused, close it, and say so on stderr (rate-limited)."""
        self.refused += 1
        link.send_bytes(link.encode_all(statustext_messages(
            mavlink.MAV_SEVERITY_ERROR, REFUSED_TEXT)))
        link.close()
        now = time.monotonic()
        if now - self._refusal_logged_s < REFUSAL_LOG_INTERVAL_S:
            self._refusals_unlogged += 1
            return
        more = f" ({self._refusals_unlogged} more refused since the last line)" \
            if self._refusals_unlogged else ""
        self._refusal_logged_s, self._refusals_unlogged = now, 0
        current = self.link.peer if self.link is not None else None
        print(f"sitl serve: refused the connection from {_address(link.peer)}: already "
              f"serving an autopilot at {_address(current)} (--takeover allows replacing "
              f"it){more}", file=self.log, flush=True)

    def _serve(self, link: TcpLink) -> None:
        """Make ``link`` the autopilot's connection (the current one is closed); send a sample."""
        old, self.link = self.link, link
        if old is not None:
            old.abort()
        if isinstance(link, ShmLink):  # the rings are reset and handed to this one
            link.accept()
        self.connections += 1
        self._clock_said = False  # a clock mismatch is said once per connection
        self._active_s = time.monotonic()
        if self._idle is not None:  # the period waiting is sent again, below
            self._idle.cancel()
            self._idle = None
        assert self._connected is not None
        self._connected.set()
        self._send(link, [], self.core.wire())
        self._pace_silent()

    def _on_link_message(self, msg: Any, link: TcpLink, peer: Address | None) -> None:
        if link is self.link:
            self._on_message(link, msg)

    def _on_link_closed(self, link: TcpLink | ShmLink) -> None:
        if self.link is link:
            self.link = None
            if isinstance(link, ShmLink):
                print(f"sitl serve: autopilot at {_address(link.peer)} gone: "
                      f"{link.stats()}", file=self.log, flush=True)
            if self._silent is not None:  # no period advances without an autopilot
                self._silent.cancel()
                self._silent = None
            if self._idle is not None:
                self._idle.cancel()
                self._idle = None

    def _on_message(self, link: TcpLink, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            if bool(msg.flags & HIL_LOCKSTEP_FLAG) != self.config.lockstep and not self._clock_said:
                self._clock_said = True  # once per connection: the two clocks disagree
                text = clock_mismatch(self.config.lockstep)
                link.send_bytes(link.encode_all(statustext_messages(
                    mavlink.MAV_SEVERITY_WARNING, text)))
                print(f"sitl serve: {text.removeprefix('sim: ')}", file=self.log, flush=True)
            if self.core.actuator(msg, lockstep=self.config.lockstep) and self.config.lockstep:
                if self.core.hold.held and time.monotonic() - self._active_s > IDLE_HELD_AFTER_S:
                    self._idle = asyncio.get_running_loop().call_later(
                        self.core.plant.period_s / self.config.speed, self._idle_step)
                else:
                    self._step()
            return
        if kind == "HEARTBEAT":  # the autopilot's 1 Hz one is no activity
            return
        self._active_s = time.monotonic()
        if self._idle is not None:  # activity: the period waiting runs now, then the message
            self._idle.cancel()
            self._idle_step()
        if kind == "BA_DISTURBANCE":
            self._send(link, self.core.disturbance(msg), ())
        elif kind == "COMMAND_LONG":
            k = self.core.plant.k
            answer = self.core.command_long(msg)
            moved = self.core.plant.k != k  # a reset: its period's sample follows the ACK
            self._send(link, answer, self.core.wire() if moved else ())
            self._pace_silent()

    def _idle_step(self) -> None:
        self._idle = None
        self._step()

    def _step(self) -> None:
        if self.core.done:
            return
        events = self.core.step()
        self._send(self.link, (*events, *self.core.rotor_wire()), self.core.wire())
        if self.core.done and self._stop is not None:
            self._stop.set()
        self._pace_silent()

    def _pace_silent(self) -> None:
        """Lockstep: a period with no AHRS sample is advanced after ``T / speed`` of wall time."""
        if self.config.lockstep and self._silent is None and self.link is not None \
                and not self.core.awaits_answer:
            self._silent = asyncio.get_running_loop().call_later(
                self.core.plant.period_s / self.config.speed, self._silent_step)

    def _silent_step(self) -> None:
        self._silent = None
        if not self.core.awaits_answer:  # a reset or an OK may have brought the AHRS back
            self._step()

    def _send(self, link: TcpLink | None, events: Sequence[Any], sample: Sequence[Any]) -> None:
        """One write of the events and the sample; dropped when the peer does not read."""
        if link is None or not link.connected:
            return
        if link.write_buffer_size > WRITE_BUFFER_LIMIT_B:
            self.dropped += 1
            return
        link.send_bytes(link.encode_all((*events, *sample)))

    async def _realtime(self) -> None:
        """Absolute-deadline ticks from the first connection (see the module docstring)."""
        assert self._connected is not None and self._stop is not None
        await self._connected.wait()
        try:
            await self._tick()
        except Exception as exc:  # noqa: BLE001 - reported, then a clean shutdown
            print(f"sitl serve: simulation stopped: {exc!r}", file=self.log)
            self.exit_code = 1
            self._stop.set()

    async def _tick(self) -> None:
        period = self.core.plant.period_s / self.config.speed
        # At most half a period spun: the event loop gets its turn every period, also at
        # --speed 10 (1.3 ms periods) with the default 2 ms spin.
        spin = min(self.config.spin_s, period / 2)
        start, n = time.monotonic(), 0
        while not self.core.done:
            deadline = start + (n + 1) * period
            # Event-loop timers have a resolution of about a millisecond: sleep until just
            # before the deadline (a turn of the loop at least), then spin on the clock.
            await asyncio.sleep(max(0.0, deadline - time.monotonic() - spin))
            while time.monotonic() < deadline:
                pass
            due = max(1, int((time.monotonic() - start) / period) - n)
            if due > 1:
                self.late_ticks += 1
            if due > MAX_BURST:
                self.slipped += due - MAX_BURST
                start += (due - MAX_BURST) * period
                due = MAX_BURST
            for _ in range(due):
                self._step()
                n += 1
                if self.core.done:
                    return


def _address(peer: Address | None) -> str:
    if peer is not None and peer[0].startswith("shm:"):  # a ShmLink's peer: (shm:NAME, pid)
        return f"{peer[0]} (pid {peer[1]})"
    return "?" if peer is None else f"{peer[0]}:{peer[1]}"


def serve(config: ServeConfig, vehicle: Vehicle, shm: str | None = None) -> int:
    """Run the simulator process until SIGINT, SIGTERM or ``--duration``; returns the exit code.

    0 on a signal or at the end of ``--duration``, 1 when the simulation itself failed.
    """
    server = Server(SimCore(vehicle, config), config, shm=shm)
    try:
        return run(server.run())
    except KeyboardInterrupt:
        return 0
    finally:
        server.close_segment()
