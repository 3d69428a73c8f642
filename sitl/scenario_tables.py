"""The checks of a scenario file's values: numbers, vectors, ``[[reference]]``, ``[[disturbance]]``.

Each function raises :class:`TableError` with ``KEY: RULE`` (the key path inside the file,
e.g. ``reference[2].yaw_deg.period_s: must be > 0, got 0``); :mod:`sitl.scenario_files`
adds the file's name.  Entries of ``[[reference]]`` and ``[[disturbance]]`` are numbered
from 1 in the order of the file.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.disturbance import Disturbance, Frame
from sitl.reference_profile import AXES, AxisValue, Profile, Ramp, Segment, Sine
from sitl.scenarios import Reference

Vec3 = tuple[float, float, float]
REFERENCE_KEYS = ("at_s", "euler_deg", *AXES, "thrust", "hold_height")
DISTURBANCE_KEYS = ("at_s", "duration_s", "torque_nm", "force_n", "frame")
_FRAMES = {"body": Frame.BODY, "world": Frame.WORLD}


class TableError(ValueError):
    """A value of a scenario file that breaks its rule: ``KEY: RULE``."""


def number(key: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite number (int or float, not a boolean), optionally > 0 or >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(float(value)):
        raise TableError(f"{key}: must be a finite number, got {value!r}")
    v = float(value)
    if positive and v <= 0.0:
        raise TableError(f"{key}: must be > 0, got {v:g}")
    if nonnegative and v < 0.0:
        raise TableError(f"{key}: must be >= 0, got {v:g}")
    return v


def vec3(key: str, value: Any, *, positive: bool = False) -> Vec3:
    """A list of three finite numbers."""
    if not isinstance(value, list) or len(value) != 3:
        raise TableError(f"{key}: must be a list of 3 numbers, got {value!r}")
    a, b, c = (number(f"{key}[{i}]", v, positive=positive) for i, v in enumerate(value))
    return (a, b, c)


def table(key: str, value: Any, known: tuple[str, ...] | set[str]) -> dict[str, Any]:
    """A TOML table whose keys are all in ``known``."""
    if not isinstance(value, dict):
        raise TableError(f"{key}: must be a table, got {value!r}")
    for k in sorted(set(value) - set(known)):
        raise TableError(f"{key}.{k}: unknown key (known: {', '.join(sorted(known))})")
    return value


def entries(key: str, value: Any) -> list[Any]:
    """An array of tables (``[[key]]``)."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise TableError(f"{key}: must be an array of tables [[{key}]]")
    return value


def _at_s(key: str, entry: dict[str, Any], duration_s: float) -> float:
    if "at_s" not in entry:
        raise TableError(f"{key}.at_s: missing (the time the entry starts, s)")
    at = number(f"{key}.at_s", entry["at_s"], nonnegative=True)
    if at > duration_s:
        raise TableError(f"{key}.at_s: {at:g} s is beyond duration_s = {duration_s:g} s")
    return at


def _axis(key: str, value: Any) -> AxisValue:
    if not isinstance(value, dict):
        return number(key, value)
    keys = set(value)
    if keys <= {"offset", "amplitude", "period_s"} and {"amplitude", "period_s"} <= keys:
        return Sine(number(f"{key}.offset", value.get("offset", 0.0)),
                    number(f"{key}.amplitude", value["amplitude"]),
                    number(f"{key}.period_s", value["period_s"], positive=True))
    if keys == {"to", "ramp_s"}:
        return Ramp(number(f"{key}.to", value["to"]),
                    number(f"{key}.ramp_s", value["ramp_s"], positive=True))
    raise TableError(f"{key}: must be a number (deg), {{ offset, amplitude, period_s }} "
                     f"(sinusoid) or {{ to, ramp_s }} (ramp), got keys {sorted(keys)}")


def reference_segment(key: str, entry: dict[str, Any], duration_s: float) -> Segment:
    """One ``[[reference]]`` entry (see :mod:`sitl.reference_profile`)."""
    table(key, entry, REFERENCE_KEYS)
    at = _at_s(key, entry, duration_s)
    axes: list[AxisValue | None] = [None, None, None]
    if "euler_deg" in entry:
        axes = list(vec3(f"{key}.euler_deg", entry["euler_deg"]))
        for name in AXES:
            if name in entry:
                raise TableError(f"{key}.{name}: euler_deg already sets it (give one of "
                                 f"euler_deg, {name})")
    for i, name in enumerate(AXES):
        if name in entry:
            axes[i] = _axis(f"{key}.{name}", entry[name])
    thrust = hold = None
    if "thrust" in entry and "hold_height" in entry:
        raise TableError(f"{key}.hold_height: thrust and hold_height exclude each other in "
                         "one entry (hold_height = true ignores the thrust)")
    if "thrust" in entry:
        thrust = number(f"{key}.thrust", entry["thrust"])
        if not 0.0 <= thrust <= 1.0:
            raise TableError(f"{key}.thrust: must be within 0..1 (of the rotors' full "
                             f"thrust), got {thrust:g}")
    if "hold_height" in entry:
        hold = entry["hold_height"]
        if not isinstance(hold, bool):
            raise TableError(f"{key}.hold_height: must be true or false, got {hold!r}")
    if all(a is None for a in axes) and thrust is None and hold is None:
        raise TableError(f"{key}: names nothing (give euler_deg, roll_deg, pitch_deg, "
                         "yaw_deg, thrust or hold_height)")
    return Segment(at, axes[0], axes[1], axes[2], thrust, hold)


def reference(value: Any, duration_s: float) -> Reference | Profile:
    """The ``[[reference]]`` array as a :class:`Reference` when one expresses it, else a Profile.

    One entry of steps and sinusoids of a common period, without thrust, is the
    single-sinusoid :class:`~sitl.scenarios.Reference` (``start_s = at_s``): the same
    values at every time, and the form the ground station streams most cheaply.
    """
    segs = [reference_segment(f"reference[{i + 1}]", e, duration_s)
            for i, e in enumerate(entries("reference", value))]
    if not segs:
        return Reference()
    segs.sort(key=lambda s: s.at_s)  # stable: of two entries at one time the later wins
    simple = _as_reference(segs[0]) if len(segs) == 1 else None
    return simple if simple is not None else Profile(tuple(segs))


def _as_reference(s: Segment) -> Reference | None:
    if s.thrust is not None or s.hold_height is not None:
        return None
    values = [s.roll_deg, s.pitch_deg, s.yaw_deg]
    if any(isinstance(v, Ramp) for v in values):
        return None
    periods = {v.period_s for v in values if isinstance(v, Sine)}
    if len(periods) > 1:
        return None
    offset = [v.offset_deg if isinstance(v, Sine) else float(v or 0.0) for v in values]
    amp = [v.amplitude_deg if isinstance(v, Sine) else 0.0 for v in values]
    return Reference(offset_deg=(offset[0], offset[1], offset[2]),
                     amplitude_deg=(amp[0], amp[1], amp[2]),
                     period_s=periods.pop() if periods else math.inf, start_s=s.at_s)


def disturbance(key: str, entry: dict[str, Any], duration_s: float) -> Disturbance:
    """One ``[[disturbance]]`` entry: a torque (N m) and force (N) pulse."""
    table(key, entry, DISTURBANCE_KEYS)
    at = _at_s(key, entry, duration_s)
    if "duration_s" not in entry:
        raise TableError(f"{key}.duration_s: missing (how long it acts, s)")
    length = number(f"{key}.duration_s", entry["duration_s"], positive=True)
    torque = vec3(f"{key}.torque_nm", entry.get("torque_nm", [0.0, 0.0, 0.0]))
    force = vec3(f"{key}.force_n", entry.get("force_n", [0.0, 0.0, 0.0]))
    if not any(torque) and not any(force):
        raise TableError(f"{key}: pushes with nothing (give a non-zero torque_nm or force_n)")
    frame = entry.get("frame", "body")
    if frame not in _FRAMES:
        raise TableError(f"{key}.frame: must be \"body\" (FRD) or \"world\" (NED), "
                         f"got {frame!r}")
    return Disturbance(start_s=at, duration_s=length, torque_nm=torque, force_n=force,
                       frame=_FRAMES[frame])


def disturbances(value: Any, duration_s: float) -> tuple[Disturbance, ...]:
    """The ``[[disturbance]]`` array, in the order of the file."""
    return tuple(disturbance(f"disturbance[{i + 1}]", e, duration_s)
                 for i, e in enumerate(entries("disturbance", value)))
