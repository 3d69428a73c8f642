"""Keyword overrides of a scenario file, checked as the file's own keys.

``fly("roll-step.toml", duration_s=2.0, kappa=0.06, expect={"final_error_deg_max": 1})``:
each keyword names a key of the scenario file (:mod:`sitl.scenario_files`); the file's
TOML is read, the overrides are put in their tables, and the result is checked by the
same parser as the file, so a bad override gets the file's rule, named as the override:
``roll-step.toml: override kappa: gains: ...``.  ``expect`` is merged into ``[expect]``
key by key (the other keywords replace the file's value).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: keyword -> its place in the file (table, key); table "" is the top level.
OVERRIDES: dict[str, tuple[str, str]] = {
    "name": ("", "name"),
    "model": ("", "model"),
    "duration_s": ("", "duration_s"),
    "seed": ("", "seed"),
    "noise": ("", "noise"),
    "kappa": ("gains", "kappa"),
    "rho": ("gains", "rho"),
    "gamma_max": ("gains", "gamma_max"),
    "euler_deg": ("initial", "euler_deg"),
    "rates_deg_s": ("initial", "rates_deg_s"),
    "height_m": ("initial", "height_m"),
    "expect": ("", "expect"),
}


class OverrideError(ValueError):
    """An override keyword that is not a key of scenario files."""


def _plain(value: Any) -> Any:
    """Tuples, numpy scalars and arrays as the TOML types (lists, float, int, bool)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalar or array
        return _plain(value.tolist())
    return value


def with_overrides(source: Path, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The TOML data of ``source`` with ``overrides`` in place (not yet checked)."""
    for key in overrides:
        if key not in OVERRIDES:
            raise OverrideError(f"{source}: override {key}: not a scenario file key "
                                f"(known: {', '.join(sorted(OVERRIDES))})")
    data: dict[str, Any] = tomllib.loads(source.read_text(encoding="utf-8"))
    for key, value in overrides.items():
        table, name = OVERRIDES[key]
        value = _plain(value)
        if key == "expect":
            if not isinstance(value, dict):
                raise OverrideError(f"{source}: override expect: must be a mapping of "
                                    f"[expect] keys, got {value!r}")
            old = data.get("expect", {})
            data["expect"] = {**old, **value} if isinstance(old, dict) else value
        elif table:
            old = data.get(table, {})
            data[table] = {**old, name: value} if isinstance(old, dict) else {name: value}
        else:
            data[name] = value
    return data


def override_named(message: str, overrides: Mapping[str, Any]) -> str | None:
    """The override a ``FILE: KEY: RULE`` error of the overridden file is about, if any."""
    parts = message.split(": ")
    if len(parts) < 3:
        return None
    key = parts[1]
    for name, (table, field) in OVERRIDES.items():
        if name not in overrides:
            continue
        full = f"{table}.{field}" if table else field
        if key == full or key.startswith((f"{full}.", f"{full}[")) \
                or (name == "expect" and key.startswith("expect")) or key == table:
            return name
    return None
