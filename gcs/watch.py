"""``gcs watch``: a live terminal view of one vehicle (rich).

:class:`WatchState` gathers the telemetry (:meth:`WatchState.update`, one message at a
time); :func:`render` is a pure function from a state to a rich renderable, so the view
can be tested without a terminal.  Shown: PX4 mode and armed state, the landed state
(EXTENDED_SYS_STATE), the estimated height above home and climb rate (ALTITUDE's
``altitude_relative``, else VFR_HUD's ``alt`` less the home altitude; VFR_HUD's ``climb``,
positive up) with the throttle, attitude (ZYX Euler in degrees and the quaternion), body
rates, the law's torque before and after saturation with the bounds' saturation flags
(BA_CONTROLLER_STATUS), motor commands (ACTUATOR_OUTPUT_STATUS), loop timing
(BA_CONTROLLER_STATUS) and the recent STATUSTEXTs.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.table import Table
from rich.text import Text

from autopilot import quaternion as quat
from gcs.connection import vehicle_link
from gcs.shell import ToolError, mode_text, stop_signals, wait_stop
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, HOME_ALT_MM
from mavlink_dialect.statustext import StatusTextAssembler

TEXTS_KEPT = 6
REFRESH_HZ = 4.0
ONCE_WAIT_S = 5.0
SLOW_STREAMS_WAIT_S = 1.5
"""``--once``: how long to wait more for the height and the landed state (s)."""
_LANDED = {mavlink.MAV_LANDED_STATE_UNDEFINED: "undefined",
           mavlink.MAV_LANDED_STATE_ON_GROUND: "on ground",
           mavlink.MAV_LANDED_STATE_IN_AIR: "in air",
           mavlink.MAV_LANDED_STATE_TAKEOFF: "taking off",
           mavlink.MAV_LANDED_STATE_LANDING: "landing"}
_SEVERITY = {0: "EMERG", 1: "ALERT", 2: "CRIT", 3: "ERROR", 4: "WARN", 5: "NOTICE", 6: "INFO",
             7: "DEBUG"}


@dataclass
class WatchState:
    """What the view shows; None where nothing has arrived yet."""

    system_id: int | None = None
    mode: str | None = None
    armed: bool | None = None
    system_status: int | None = None
    q: tuple[float, float, float, float] | None = None
    rates_rad_s: tuple[float, float, float] | None = None
    gamma_unsat_nm: tuple[float, float, float] | None = None
    gamma_nm: tuple[float, float, float] | None = None
    saturated: int = 0
    fault: int = 0
    kappa: float | None = None
    lyapunov_w: float | None = None
    period_mean_s: float | None = None
    period_min_s: float | None = None
    period_max_s: float | None = None
    period_rms_s: float | None = None
    late_count: int | None = None
    loop_count: int | None = None
    watchdog_trips: int | None = None
    motors: tuple[float, ...] | None = None
    load: float | None = None
    height_m: float | None = None
    """Estimated height above home (m): ALTITUDE, else VFR_HUD."""
    climb_m_s: float | None = None
    """Climb rate (m/s, positive up): VFR_HUD."""
    altitude_amsl_m: float | None = None
    throttle_pct: int | None = None
    landed_state: int | None = None
    _height_from_altitude: bool = field(default=False, repr=False)
    texts: deque[tuple[int, str]] = field(default_factory=lambda: deque(maxlen=TEXTS_KEPT))
    messages: int = 0
    _assembler: StatusTextAssembler = field(default_factory=StatusTextAssembler, repr=False)

    def update(self, msg: Any) -> None:
        """Take one message from the vehicle."""
        self.messages += 1
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
            self.system_id = msg.get_srcSystem()
            self.mode = mode_text(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.system_status = int(msg.system_status)
        elif kind == "ATTITUDE_QUATERNION":
            self.q = (msg.q1, msg.q2, msg.q3, msg.q4)
            self.rates_rad_s = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        elif kind == "BA_CONTROLLER_STATUS":
            self.gamma_unsat_nm = tuple(msg.gamma_unsat_nm)  # type: ignore[assignment]
            self.gamma_nm = tuple(msg.gamma_nm)  # type: ignore[assignment]
            self.saturated, self.fault = int(msg.saturated), int(msg.fault)
            self.kappa, self.lyapunov_w = msg.kappa, msg.lyapunov_w
            self.period_mean_s, self.period_min_s = msg.period_mean_s, msg.period_min_s
            self.period_max_s, self.period_rms_s = msg.period_max_s, msg.period_rms_s
            self.late_count, self.loop_count = int(msg.late_count), int(msg.loop_count)
            self.watchdog_trips = int(getattr(msg, "watchdog_trips", 0))
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            self.motors = tuple(msg.actuator[:max(0, min(int(msg.active), 32))])
        elif kind == "SYS_STATUS":
            self.load = msg.load / 1000.0
        elif kind == "ALTITUDE":
            self.height_m, self._height_from_altitude = float(msg.altitude_relative), True
            self.altitude_amsl_m = float(msg.altitude_amsl)
        elif kind == "VFR_HUD":
            self.climb_m_s, self.throttle_pct = float(msg.climb), int(msg.throttle)
            if not self._height_from_altitude:
                self.height_m = float(msg.alt) - HOME_ALT_MM / 1000.0
                self.altitude_amsl_m = float(msg.alt)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind == "STATUSTEXT":
            got = self._assembler.add(msg)
            if got is not None:
                self.texts.append(got)

    @property
    def complete(self) -> bool:
        """True once the heartbeat and the attitude have arrived (enough for ``--once``)."""
        return self.mode is not None and self.q is not None


def _num(value: float | None, fmt: str) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return format(value, fmt)


def render(state: WatchState) -> RenderableType:
    """The view of ``state`` (pure)."""
    head = Table.grid(padding=(0, 2))
    armed = "-" if state.armed is None else ("ARMED" if state.armed else "disarmed")
    head.add_row(Text(f"system {state.system_id if state.system_id is not None else '-'}",
                      style="bold"),
                 Text(f"mode {state.mode or '-'}", style="bold cyan"),
                 Text(armed, style="bold red" if state.armed else "green"),
                 f"load {_num(None if state.load is None else 100 * state.load, '.1f')} %")
    landed = "-" if state.landed_state is None else _LANDED.get(state.landed_state,
                                                                str(state.landed_state))
    height = Table(title="height", title_justify="left")
    for col in ("height (m)", "climb (m/s)", "AMSL (m)", "throttle (%)", "landed"):
        height.add_column(col, justify="right")
    height.add_row(_num(state.height_m, ".2f"), _num(state.climb_m_s, "+.2f"),
                   _num(state.altitude_amsl_m, ".1f"), _num(state.throttle_pct, "d"), landed)

    att = Table(title="attitude", title_justify="left", expand=False)
    for col in ("", "roll (x)", "pitch (y)", "yaw (z)"):
        att.add_column(col, justify="right")
    if state.q is not None:
        euler = [math.degrees(float(a)) for a in quat.to_euler_zyx(state.q)]
        att.add_row("angle (deg)", *(f"{a:8.2f}" for a in euler))
    else:
        att.add_row("angle (deg)", "-", "-", "-")
    rates = state.rates_rad_s
    att.add_row("rate (deg/s)", *((f"{math.degrees(r):8.2f}" for r in rates) if rates
                                  else ("-",) * 3))
    unsat, gamma = state.gamma_unsat_nm, state.gamma_nm
    att.add_row("torque law (N m)", *((f"{v:8.4f}" for v in unsat) if unsat else ("-",) * 3))
    att.add_row("torque sat (N m)", *(
        (Text(f"{v:8.4f}", style="bold yellow" if state.saturated >> i & 1 else "")
         for i, v in enumerate(gamma)) if gamma else ("-",) * 3))
    q_text = ("q = [" + ", ".join(f"{v:+.5f}" for v in state.q) + "]") if state.q else "q = -"

    motors = Table(title="motors (0..1)", title_justify="left")
    n = len(state.motors) if state.motors else 4
    for i in range(n):
        motors.add_column(f"{i + 1}", justify="right")
    motors.add_row(*((f"{u:.3f}" for u in state.motors) if state.motors else ("-",) * n))

    loop = Table(title="control loop", title_justify="left")
    for col in ("mean (ms)", "min (ms)", "max (ms)", "rms err (ms)", "late", "loops",
                "watchdog", "kappa", "W"):
        loop.add_column(col, justify="right")

    def ms(v: float | None) -> str:
        return _num(None if v is None else 1e3 * v, ".3f")

    loop.add_row(ms(state.period_mean_s), ms(state.period_min_s), ms(state.period_max_s),
                 ms(state.period_rms_s), _num(state.late_count, "d"),
                 _num(state.loop_count, "d"), _num(state.watchdog_trips, "d"),
                 _num(state.kappa, ".4g"),
                 _num(state.lyapunov_w, ".4g"))
    faults = []
    if state.fault & 1:
        faults.append("non-finite input")
    if state.fault & 2:
        faults.append("AHRS watchdog")
    texts = Text("\n".join(f"[{_SEVERITY.get(s, s)}] {t}" for s, t in state.texts) or "-")
    parts: list[RenderableType] = [head, height, att, Text(q_text), motors, loop]
    if faults:
        parts.append(Text("FAULT: " + ", ".join(faults), style="bold red"))
    parts += [Text("recent messages", style="bold"), texts]
    return Group(*parts)


async def cmd_watch(args: argparse.Namespace) -> int:
    """``watch [--duration S] [--once]``."""
    state = WatchState()
    console = Console()
    async with vehicle_link(args) as client:
        client.subscribe("*", state.update)
        if args.once:
            deadline = time.monotonic() + ONCE_WAIT_S
            while not state.complete and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.3)  # one more round of the slower streams
            slow = time.monotonic() + SLOW_STREAMS_WAIT_S
            while (state.height_m is None or state.landed_state is None) and \
                    time.monotonic() < slow:  # the 1 Hz ones (EXTENDED_SYS_STATE, ...)
                await asyncio.sleep(0.05)
            if not state.complete:
                raise ToolError(f"no attitude from the vehicle within {ONCE_WAIT_S:g} s")
            console.print(render(state))
            return 0
        # refreshed from the event loop (no refresh thread)
        with stop_signals() as stop, Live(render(state), console=console,
                                          auto_refresh=False) as live:
            async def refresh() -> None:
                while True:
                    await asyncio.sleep(1.0 / REFRESH_HZ)
                    live.update(render(state), refresh=True)

            task = asyncio.create_task(refresh())
            try:
                await wait_stop(stop, args.duration)
            finally:
                task.cancel()
                live.update(render(state))
    return 0
