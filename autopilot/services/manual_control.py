"""Stick input: MANUAL_CONTROL and RC_CHANNELS_OVERRIDE into ``state.sticks``, as PX4 reads them.

- MANUAL_CONTROL (QGroundControl's joystick and virtual joystick, MAVSDK's ManualControl
  plugin): for this vehicle when ``target`` is our system id (0, "every system", is taken
  too, as PX4's receiver does).  ``x`` pitch (forward positive), ``y`` roll (right), ``r``
  yaw (clockwise) in -1000..1000, ``z`` throttle in 0..1000 (PX4's interpretation of the
  spec's -1000..1000: 0 is throttle fully down); divided by 1000 into
  :class:`~autopilot.manual.Sticks`.  An axis at INT16_MAX is "invalid" (MAVLink spec): it
  reads centred (throttle at mid stick).  Any other value outside its range: the message
  is ignored, with a STATUSTEXT (one per run of bad messages, again at most every
  :data:`BAD_TEXT_INTERVAL_US` while they go on).
- RC_CHANNELS_OVERRIDE (MAVProxy's ``rc``): for us when ``target_system`` and
  ``target_component`` are ours or 0.  Per the MAVLink spec, channels 1-8: UINT16_MAX is
  "no change", 0 "release"; channels 9-18: 0 and UINT16_MAX are "no change", UINT16_MAX - 1
  "release".  The channels are remembered between messages (an override holds until
  changed or released).  A pulse must be within PX4's valid range 500..2500 us
  (``RC_INPUT_LOWEST_MIN_US`` .. ``RC_INPUT_HIGHEST_MAX_US``), else the message is ignored
  with a STATUSTEXT as above; it is then clamped to PX4's default calibration
  ``RC_MIN`` .. ``RC_MAX`` = 1000..2000 us.  The sticks come from the channels
  ``RC_MAP_ROLL``, ``RC_MAP_PITCH``, ``RC_MAP_THROTTLE``, ``RC_MAP_YAW``: throttle
  ``(pwm - 1000) / 1000``, the others ``(pwm - 1500) / 500`` (uncalibrated PX4: a higher
  pulse is right roll, nose down, clockwise yaw).  A mapped stick whose channel is not
  overridden rests at centre (throttle at mid stick: hover in STABILIZED, height hold in
  ALTCTL); while none of the four mapped channels is overridden the message gives no
  sticks.

Each accepted input sets ``state.sticks`` and ``state.sticks_us`` (now); the last input of
either kind wins.  What the modes do with them, and the stick loss after
``COM_RC_LOSS_T``, is the control step's (:mod:`autopilot.step`).

Arming with the sticks (PX4 Commander's throttle rule) is :mod:`autopilot.prearm`'s.

The sticks in use are echoed as RC_CHANNELS (:func:`autopilot.telemetry_source.rc_channels`,
streamed as PX4 does: 5 Hz on the GCS link, 20 Hz on the API link).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from autopilot.core import FlightCore
from autopilot.manual import RC_MAX_US, RC_MIN_US, Sticks, channel_sticks
from autopilot.services.effects import Effect, Text
from mavlink_dialect import mavlink

_M = mavlink
INT16_MAX = 32767
UINT16_MAX = 65535
RC_CHANNELS = 18
RC_PULSE_VALID_US = (500, 2500)
"""PX4's ``RC_INPUT_LOWEST_MIN_US`` .. ``RC_INPUT_HIGHEST_MAX_US``: a pulse outside is not RC."""
RC_MAP_NAMES = ("RC_MAP_ROLL", "RC_MAP_PITCH", "RC_MAP_THROTTLE", "RC_MAP_YAW")
BAD_TEXT_INTERVAL_US = 10_000_000


def manual_control_sticks(x: int, y: int, z: int, r: int) -> Sticks | str:
    """The sticks of MANUAL_CONTROL's axes, or why they are refused."""
    values = []
    for name, v, lo, centre in (("x", x, -1000, 0), ("y", y, -1000, 0), ("z", z, 0, 500),
                                ("r", r, -1000, 0)):
        if v == INT16_MAX:
            v = centre
        elif not lo <= v <= 1000:
            return f"{name} = {v} outside {lo}..1000"
        values.append(v / 1000.0)
    return Sticks(values[0], values[1], values[2], values[3])


def apply_override(channels: list[int | None], raw: Sequence[int]) -> str | None:
    """Apply RC_CHANNELS_OVERRIDE's ``chan1_raw..chan18_raw`` to the held ``channels``.

    Returns why the message is refused (``channels`` unchanged then), else None.
    """
    new = list(channels)
    lo, hi = RC_PULSE_VALID_US
    for i, v in enumerate(raw):
        low_bank = i < 8
        if v == UINT16_MAX or (not low_bank and v == 0):
            continue  # no change
        if (low_bank and v == 0) or (not low_bank and v == UINT16_MAX - 1):
            new[i] = None  # released
        elif lo <= v <= hi:
            new[i] = min(max(v, RC_MIN_US), RC_MAX_US)
        else:
            return f"channel {i + 1} = {v} us outside {lo}..{hi}"
    channels[:] = new
    return None


def rc_map(core: FlightCore) -> tuple[int, int, int, int]:
    """``RC_MAP_ROLL``, ``RC_MAP_PITCH``, ``RC_MAP_THROTTLE``, ``RC_MAP_YAW``."""
    a, b, c, d = (int(core.params.value(n)) for n in RC_MAP_NAMES)
    return a, b, c, d


class ManualControlService:
    """MANUAL_CONTROL and RC_CHANNELS_OVERRIDE of one vehicle (a message in, effects out)."""

    def __init__(self, core: FlightCore) -> None:
        self.core = core
        self.channels: list[int | None] = [None] * RC_CHANNELS
        """The overridden pulse (us) of each channel, None where not overridden."""
        self._bad_text_us: int | None = None
        """Time of the last refusal text of the current run of bad messages; None: none."""
        core.on_reset.append(self.forget)

    def forget(self) -> None:
        """A reset: no channel is overridden any more (as at start)."""
        self.channels = [None] * RC_CHANNELS
        self._bad_text_us = None

    def manual_control(self, msg: Any) -> list[Effect]:
        """One MANUAL_CONTROL."""
        if msg.target not in (0, self.core.system_id):
            return []
        sticks = manual_control_sticks(msg.x, msg.y, msg.z, msg.r)
        if isinstance(sticks, str):
            return self._refused(f"MANUAL_CONTROL ignored: {sticks}")
        return self._accept(sticks)

    def rc_channels_override(self, msg: Any) -> list[Effect]:
        """One RC_CHANNELS_OVERRIDE."""
        if not self.core.for_us(msg):
            return []
        raw = [getattr(msg, f"chan{i}_raw") for i in range(1, RC_CHANNELS + 1)]
        reason = apply_override(self.channels, raw)
        if reason is not None:
            return self._refused(f"RC_CHANNELS_OVERRIDE ignored: {reason}")
        sticks = channel_sticks(self.channels, rc_map(self.core))
        return [] if sticks is None else self._accept(sticks)

    def _accept(self, sticks: Sticks) -> list[Effect]:
        st = self.core.state
        st.sticks, st.sticks_us = sticks, self.core.now_us
        self._bad_text_us = None
        return []

    def _refused(self, text: str) -> list[Effect]:
        now = self.core.now_us
        last = self._bad_text_us
        if last is not None and 0 <= now - last < BAD_TEXT_INTERVAL_US:
            return []
        self._bad_text_us = now
        return [Text(_M.MAV_SEVERITY_WARNING, text, to_sender=True)]

