r"""Writing TOML: the one writer of the stack's configuration files (``tomllib`` only reads).

Used for the merged vehicle file a flight starts its children with
(:mod:`gcs.flight_setup`, :mod:`gcs.flight_stack`) and for the scenario file that replays a
Monte Carlo case (:func:`sitl.scenario_files.scenario_toml`).  The text's parse by
``tomllib`` is the value written: floats by ``repr`` (exact round trip), NaN and
infinities by their TOML names, strings as basic strings (``"`` and ``\`` escaped, control
characters as ``\uXXXX``, every other character as itself: a ``\u`` escape of a
surrogate, as JSON writes characters beyond U+FFFF, is not TOML), tables and arrays of
tables inline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

_ESCAPES = {0x22: '\\"', 0x5C: "\\\\", 0x7F: "\\u007f",
            **{c: f"\\u{c:04x}" for c in range(0x20)}}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string."""
    return '"' + text.translate(_ESCAPES) + '"'


class TomlWriteError(ValueError):
    """A value TOML has no type for; the message names it."""


def toml_value(value: Any) -> str:
    """``value`` as one inline TOML value (tables inline, arrays of tables inline)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{toml_string(str(k))} = {toml_value(v)}"
                                for k, v in value.items()) + " }"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TomlWriteError(f"cannot be written as TOML: {value!r} ({type(value).__name__})")


def toml_document(data: Mapping[str, Any]) -> str:
    """A TOML document whose parse is ``data`` (every key at the top, values inline)."""
    return "".join(f"{toml_string(k)} = {toml_value(v)}\n" for k, v in data.items())
