"""MAVLink parameter protocol on the wire: types, the byte-wise value encoding, names.

Parameters follow the MAVLink parameter protocol (https://mavlink.io/en/services/parameter.html):
a name of at most 16 characters (``param_id``), a type, a value and an index.

Wire encoding (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``, what PX4 does and what
QGroundControl and MAVProxy expect of a PX4 vehicle): the float ``param_value`` field carries
a REAL32 as itself and an INT32 as its four bytes reinterpreted as a float32
(``struct '<i' -> '<f'``).

Signalling-NaN patterns: an int32 whose bit pattern is a float32 *signalling* NaN
(``0x7F800001..0x7FBFFFFF`` = 2139095041..2143289343 and ``0xFF800001..0xFFBFFFFF`` =
-8388607..-4194305) cannot be carried by a Python float on this interpreter: converting the
float32 to a double sets the quiet bit (bit 22), so ``-8388607`` would arrive as ``-4194303``.
Quiet-NaN patterns such as ``-1`` (``0xFFFFFFFF``) survive pymavlink bit-exactly.
:func:`encode_wire` therefore refuses the signalling patterns (``ValueError``) and the store
never holds them (no parameter range contains them, and :meth:`ParamStore.set` refuses them).

"""

from __future__ import annotations

import math
import struct
from enum import IntEnum
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.fields import text_of

Number = int | float

PARAM_ID_LEN = 16
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1


class ParamType(IntEnum):
    """MAVLink parameter types the store supports (``MAV_PARAM_TYPE``)."""

    INT32 = mavlink.MAV_PARAM_TYPE_INT32
    REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


def to_float32(value: float) -> float:
    """``value`` rounded to the nearest float32 (NaN and infinities pass through).

    Raises ``OverflowError`` for finite values beyond the float32 range.
    """
    return struct.unpack("<f", struct.pack("<f", value))[0]


def shortest_float32(value: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``value``.

    0.075, not 0.07500000298023224: how a REAL32 parameter is written for people and JSON.
    """
    for digits in range(6, 10):
        candidate = float(f"{value:.{digits}g}")
        if to_float32(candidate) == to_float32(value):
            return candidate
    return value


def is_signalling_nan_pattern(value: int) -> bool:
    """True when the int32 ``value``'s bits are a float32 signalling NaN (see module doc)."""
    bits = value & 0xFFFFFFFF
    return (bits & 0x7F800000) == 0x7F800000 and (bits & 0x007FFFFF) != 0 \
        and not bits & 0x00400000


def encode_wire(value: Number, param_type: ParamType | int) -> float:
    """The ``param_value`` float that carries ``value`` (byte-wise encoding, as PX4).

    Raises ``ValueError`` for an INT32 that is not an integer in the int32 range or whose
    bits are a signalling NaN, and for a REAL32 beyond the float32 range.
    """
    if param_type == ParamType.REAL32:
        try:
            return to_float32(float(value))
        except OverflowError as exc:
            raise ValueError(f"{value!r} is beyond the float32 range") from exc
    if param_type == ParamType.INT32:
        as_int = as_integer(value)
        if as_int is None or not INT32_MIN <= as_int <= INT32_MAX:
            raise ValueError(f"{value!r} is not an int32")
        if is_signalling_nan_pattern(as_int):
            raise ValueError(f"int32 {as_int} is a float32 signalling-NaN pattern that a "
                             "Python float cannot carry bit-exactly")
        return struct.unpack("<f", struct.pack("<i", as_int))[0]
    raise ValueError(f"unsupported parameter type {param_type!r}")


def decode_wire(wire: float, param_type: ParamType | int) -> Number:
    """The value carried by the ``param_value`` float ``wire`` (inverse of :func:`encode_wire`).

    REAL32 gives a float (float32-exact, possibly NaN or infinite: the store refuses those);
    INT32 gives the int32 whose bytes are ``wire``'s float32 bytes.
    """
    if param_type == ParamType.REAL32:
        return to_float32(float(wire))
    if param_type == ParamType.INT32:
        return struct.unpack("<i", struct.pack("<f", float(wire)))[0]
    raise ValueError(f"unsupported parameter type {param_type!r}")


def as_integer(value: object) -> int | None:
    """``value`` as an int if it is an integral int or float (not a bool), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return None


def param_name(msg: Any) -> str:
    """The ``param_id`` of a PARAM_* message as text (NUL-terminated char[16])."""
    return text_of(msg.param_id)


def param_value(msg: Any) -> Number:
    """The value a PARAM_VALUE (or PARAM_SET) carries, by its ``param_type``.

    INT32 gives the int; any other type the float32 value as sent.
    """
    if int(msg.param_type) == ParamType.INT32:
        return int(decode_wire(msg.param_value, ParamType.INT32))
    return float(msg.param_value)
