"""The parameter store: named PX4-style parameters, their rules and their file.

Parameters follow the MAVLink parameter protocol (https://mavlink.io/en/services/parameter.html):
a name of at most 16 characters (``param_id``), a type, a value and an index (its position
in the table, so ``param_index`` / ``param_count`` of PARAM_VALUE).  Two types only:

- ``REAL32``: the value is a float32.  Values are *held* as float32 (rounded on entry, the
  defaults too), as PX4 holds them, so the value a GCS reads back is the value it wrote and
  Theorem 1's bound ``kappa <= min(gamma_max)/2`` is checked on the numbers the law will
  really use (float32 rounding commutes with halving, so the bound itself stays reachable).
- ``INT32``: a signed 32-bit integer.

Wire encoding: :mod:`mavlink_dialect.params_wire`.

Theorem 1: a set of the ``ATT_*`` gains that breaks ``0 < kappa <= min(gamma_max)/2``,
``rho_i > 0`` or ``gamma_max_i > 0`` is refused; the check is :class:`autopilot.law.Gains`
itself, and its :class:`~autopilot.law.GainError` message is the reason.  Next to it, the
floor of kappa: ``kappa >= KAPPA_MIN_FRACTION * min(gamma_max)/2`` (:data:`KAPPA_MIN_FRACTION`
says why).

Persistence: :meth:`ParamStore.save` writes the values that differ from the defaults to
the params file (:mod:`autopilot.params_file`); :meth:`ParamStore.load` applies such a
file through the same checks as a PARAM_SET.  The table is :mod:`autopilot.param_table`.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from airframe.capability import Capability
from airframe.vehicle import Vehicle
from autopilot import params_file
from autopilot.gain_params import ATT_GAIN_NAMES, gains_from
from autopilot.law import GainError, Gains
from autopilot.param_table import ParamDef, default_params
from mavlink_dialect.params_wire import (
    INT32_MAX,
    INT32_MIN,
    Number,
    ParamType,
    as_integer,
    decode_wire,
    encode_wire,
    is_signalling_nan_pattern,
    shortest_float32,
    to_float32,
)

ChangeListener = Callable[[str, Number], None]

KAPPA_MIN_FRACTION = 0.01
"""Floor of kappa as a fraction of Theorem 1's maximum ``min(gamma_max)/2``.

By eq. (11)/(26) the torque that corrects an attitude error of angle theta about axis i
(at rest) is ``kappa sin(theta/2)``.  At kappa = 1 % of the maximum (0.75 mN m with the
paper's gains) a 90 deg error gives 0.53 mN m, the roll torque of a 0.1 % rotor-speed
mismatch at hover (d b 2 s ds with s = 199 rad/s) and an angular acceleration of
0.064 rad/s^2 (J = 8.28e-3 kg m^2): 7 s to correct 90 deg.  Below it the law is off in
practice (``ATT_KAPPA = 1e-45`` let a 0.05 N m push tumble the vehicle).  Compared with a
relative slack of float32's resolution, so the floor itself is accepted."""

MAX_LOAD_WARNINGS = 10
"""At most this many warning lines for one params file (the rest are counted)."""


def kappa_floor_nm(gamma_max_nm: Sequence[float]) -> float:
    """Smallest kappa accepted (N m): :data:`KAPPA_MIN_FRACTION` of ``min(gamma_max)/2``."""
    return KAPPA_MIN_FRACTION * min(gamma_max_nm) / 2.0


# ----------------------------------------------------------------------------- the store
class Param(NamedTuple):
    """A parameter's current state, as a PARAM_VALUE reports it."""

    name: str
    value: Number
    type: ParamType
    index: int

    @property
    def wire(self) -> float:
        """The ``param_value`` float for PARAM_VALUE (byte-wise encoding)."""
        return encode_wire(self.value, self.type)


class SetResult(NamedTuple):
    """Outcome of :meth:`ParamStore.set`.

    ``value`` is the parameter's value after the call (the old one when refused, None for
    an unknown name); ``reason`` says why it was refused; ``changed`` is True when the
    value is different now.
    """

    accepted: bool
    value: Number | None
    reason: str | None
    changed: bool


class ParamStore:
    """The parameters of one vehicle, in table order.

    Listeners registered with :meth:`on_change` are called ``callback(name, value)`` after
    every accepted change (not for a set to the current value).
    """

    def __init__(self, definitions: Sequence[ParamDef]) -> None:
        self._defs: tuple[ParamDef, ...] = tuple(definitions)
        self._index = {d.name: i for i, d in enumerate(self._defs)}
        if len(self._index) != len(self._defs):
            raise ValueError("duplicate parameter names in the table")
        self._defaults: list[Number] = []
        for d in self._defs:
            value, reason = self._coerce(d, d.default)
            if reason is None:
                reason = self._range_reason(d, value)
            if reason is not None:
                raise ValueError(f"default of {d.name}: {reason}")
            self._defaults.append(value)
        self._values: list[Number] = list(self._defaults)
        self._listeners: list[ChangeListener] = []
        if all(n in self._index for n in ATT_GAIN_NAMES):
            reason = self._theorem1_reason({})
            if reason is not None:
                raise ValueError(f"default gains: {reason}")

    @classmethod
    def for_vehicle(cls, *, hover_thrust: float, gains: Gains | None = None,
                    sign_selection: bool = True, system_id: int = 1,
                    capability: Capability | None = None) -> ParamStore:
        """A store over :func:`default_params` (same arguments)."""
        return cls(default_params(hover_thrust=hover_thrust, gains=gains,
                                  sign_selection=sign_selection, system_id=system_id,
                                  capability=capability))

    @classmethod
    def for_airframe(cls, vehicle: Vehicle, *, gains: Gains | None = None,
                     system_id: int = 1) -> ParamStore:
        """The store of ``vehicle``: its hover thrust and its :class:`Capability` bounds."""
        hover = min(1.0, vehicle.hover_thrust_n / vehicle.geometry.max_thrust_n)
        return cls.for_vehicle(hover_thrust=hover, gains=gains, system_id=system_id,
                               capability=Capability.of(vehicle))

    # ------------------------------------------------------------------ reading
    @property
    def count(self) -> int:
        """Number of parameters (PARAM_VALUE ``param_count``)."""
        return len(self._defs)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in index order."""
        return tuple(d.name for d in self._defs)

    @property
    def definitions(self) -> tuple[ParamDef, ...]:
        """The table, in index order."""
        return self._defs

    def index_of(self, name: str) -> int | None:
        """Index of ``name``, None when unknown."""
        return self._index.get(name)

    def definition(self, name: str) -> ParamDef | None:
        """Definition of ``name``, None when unknown."""
        i = self._index.get(name)
        return None if i is None else self._defs[i]

    def get(self, name: str) -> Param | None:
        """Current state of ``name``, None when unknown."""
        i = self._index.get(name)
        return None if i is None else self.get_index(i)

    def get_index(self, index: int) -> Param | None:
        """Current state of the parameter at ``index``, None when out of range."""
        if not 0 <= index < len(self._defs):
            return None
        d = self._defs[index]
        return Param(d.name, self._values[index], d.type, index)

    def __iter__(self) -> Iterator[Param]:
        """Every parameter in index order (PARAM_REQUEST_LIST)."""
        return iter([Param(d.name, v, d.type, i)
                     for i, (d, v) in enumerate(zip(self._defs, self._values, strict=True))])

    def value(self, name: str) -> Number:
        """Current value of ``name``; ``KeyError`` when unknown."""
        return self._values[self._index[name]]

    def default(self, name: str) -> Number:
        """Default value of ``name``; ``KeyError`` when unknown."""
        return self._defaults[self._index[name]]

    def gains(self) -> Gains:
        """The law's gains from the ``ATT_*`` parameters (valid by construction)."""
        return gains_from(self.value)

    @property
    def sign_selection(self) -> bool:
        """True when ``ATT_SIGN_SEL`` selects the sign-selecting law (26)/(28)."""
        return self.value("ATT_SIGN_SEL") != 0

    # ------------------------------------------------------------------ writing
    def on_change(self, callback: ChangeListener) -> None:
        """Call ``callback(name, value)`` after every accepted change."""
        self._listeners.append(callback)

    def set(self, name: str, value: object) -> SetResult:
        """Set ``name`` to ``value`` (in the parameter's unit) if every rule allows it.

        Refused: unknown names, non-numbers, NaN or infinity, INT32 values that are not
        integral, values outside ``[min, max]``, a read-only parameter set to another value,
        and ``ATT_*`` values that would break Theorem 1.
        """
        return self.set_many({name: value})[name]

    def set_from_wire(self, name: str, wire: float) -> SetResult:
        """:meth:`set` from a PARAM_SET ``param_value``, decoded with the parameter's type."""
        d = self.definition(name)
        if d is None:
            return SetResult(False, None, f"unknown parameter {name!r}", False)
        return self.set(name, decode_wire(wire, d.type))

    def set_many(self, values: Mapping[str, object]) -> dict[str, SetResult]:
        """Set several parameters at once; the ``ATT_*`` gains among them are checked together.

        Each value is checked on its own first; then the accepted ``ATT_*`` values are
        checked against Theorem 1 *together* (so a file can raise ``ATT_KAPPA`` and
        ``ATT_GMAX_*`` in one go); if together they break it, all of them are refused.
        Listeners are called once per changed parameter, after every value is in place.
        """
        results: dict[str, SetResult] = {}
        pending: dict[str, Number] = {}
        for name, raw in values.items():
            i = self._index.get(name)
            if i is None:
                results[name] = SetResult(False, None, f"unknown parameter {name!r}", False)
                continue
            d = self._defs[i]
            current = self._values[i]
            value, reason = self._coerce(d, raw)
            if reason is None and d.read_only and value != current:
                reason = f"{name} is read-only ({current})"
            if reason is None and name not in ATT_GAIN_NAMES:
                reason = self._range_reason(d, value)
            if reason is not None:
                results[name] = SetResult(False, current, reason, False)
            else:
                pending[name] = value
        gain_names = [n for n in pending if n in ATT_GAIN_NAMES]
        if gain_names:
            reason = self._theorem1_reason({n: pending[n] for n in gain_names})
            if reason is None:
                for n in gain_names:
                    reason = reason or self._range_reason(self._defs[self._index[n]],
                                                          pending[n])
            if reason is not None:
                for n in gain_names:
                    del pending[n]
                    results[n] = SetResult(False, self.value(n), reason, False)
        changed: list[str] = []
        for name, value in pending.items():
            i = self._index[name]
            is_new = value != self._values[i]
            self._values[i] = value
            results[name] = SetResult(True, value, None, is_new)
            if is_new:
                changed.append(name)
        for name in changed:
            for callback in self._listeners:
                callback(name, self.value(name))
        return {name: results[name] for name in values}

    # ------------------------------------------------------------------ rules
    @staticmethod
    def _coerce(d: ParamDef, raw: object) -> tuple[Number, str | None]:
        """``raw`` in the parameter's type, or a reason why it cannot be."""
        if isinstance(raw, bool) or not isinstance(raw, numbers.Real):
            return 0, f"{d.name}: {raw!r} is not a number"
        raw = int(raw) if isinstance(raw, numbers.Integral) else float(raw)
        if isinstance(raw, float) and not math.isfinite(raw):
            return 0, f"{d.name}: {raw!r} is not a finite number"
        if d.type == ParamType.INT32:
            as_int = as_integer(raw)
            if as_int is None:
                return 0, f"{d.name} is an integer parameter, got {raw!r}"
            if not INT32_MIN <= as_int <= INT32_MAX:
                return 0, f"{d.name}: {as_int} is outside the int32 range"
            if is_signalling_nan_pattern(as_int):
                return 0, f"{d.name}: {as_int} cannot be sent exactly over MAVLink"
            return as_int, None
        try:
            value = to_float32(float(raw))
        except OverflowError:
            return 0, f"{d.name}: {raw!r} is beyond the float32 range"
        return value, None

    @staticmethod
    def _range_reason(d: ParamDef, value: Number) -> str | None:
        lo = None if d.min is None else (to_float32(d.min) if d.type == ParamType.REAL32
                                         else d.min)
        hi = None if d.max is None else (to_float32(d.max) if d.type == ParamType.REAL32
                                         else d.max)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            unit = f" {d.unit}" if d.unit else ""
            bounds = f"[{'-inf' if d.min is None else f'{d.min:g}'}, " \
                     f"{'inf' if d.max is None else f'{d.max:g}'}]"
            return f"{d.name}: {value:g} is outside {bounds}{unit}"
        return None

    def _theorem1_reason(self, candidate: Mapping[str, Number]) -> str | None:
        """Why the gains with ``candidate`` applied are refused (Theorem 1, kappa's floor)."""
        try:
            g = gains_from(lambda name: candidate.get(name, self.value(name)))
        except GainError as exc:
            return str(exc)
        floor = kappa_floor_nm(g.gamma_max_nm)
        if g.kappa < floor * (1.0 - 2.0**-22):
            return (f"kappa {g.kappa:g} N m is below {floor:g} N m, "
                    f"{KAPPA_MIN_FRACTION:.0%} of Theorem 1's maximum min(ATT_GMAX_*)/2 = "
                    f"{min(g.gamma_max_nm) / 2.0:g} N m: the law would be off (a 90 deg "
                    f"error would give {g.kappa * math.sqrt(0.5):.2g} N m)")
        return None

    # ------------------------------------------------------------------ persistence
    def changed_values(self) -> dict[str, Number]:
        """The values that differ from the defaults, in index order, JSON-ready."""
        out: dict[str, Number] = {}
        for d, value, default in zip(self._defs, self._values, self._defaults, strict=True):
            if value != default:
                out[d.name] = shortest_float32(value) if d.type == ParamType.REAL32 else value
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`changed_values` to ``path`` (:func:`autopilot.params_file.write`)."""
        params_file.write(path, self.changed_values())

    def load(self, path: str | os.PathLike[str]) -> list[str]:
        """Apply a params file through the same checks as a PARAM_SET; return warnings.

        A missing file changes nothing and gives no warning; a file that cannot be read as
        a JSON object gives one warning and keeps every value
        (:func:`autopilot.params_file.read`).  Unknown names are ignored with a warning;
        values :meth:`set` refuses (e.g. gains breaking Theorem 1) are ignored with a
        warning naming the reason.
        """
        target = Path(path)
        data, warnings = params_file.read(target)
        known = {}
        for name, value in data.items():
            if name in self._index:
                known[name] = value
            else:
                warnings.append(f"{target}: unknown parameter {name!r} ignored")
        for name, result in self.set_many(known).items():
            if not result.accepted:
                value = repr(data[name])
                value = value if len(value) <= 40 else value[:37] + "..."
                reason = (result.reason or "").removeprefix(f"{name}: ")  # named once
                warnings.append(f"{target}: {name} = {value} ignored: {reason}")
        if len(warnings) > MAX_LOAD_WARNINGS:
            more = len(warnings) - MAX_LOAD_WARNINGS + 1
            warnings[MAX_LOAD_WARNINGS - 1:] = [f"{target}: {more} more entries ignored"]
        return warnings
