"""Scenario files: the TOML subset of issue 13 that ``sitl simulate FILE`` flies.

The Monte Carlo writes its worst cases in this form; ``sitl simulate FILE`` replays them
(noise off: the batch law sees the true state).  Keys (every one optional but ``[initial]``
values must have three numbers)::

    name = "mc-rigid-body-bounded-case-17"
    description = "..."
    model = "rigid-body"            # or "quadrotor"
    law = "bounded"                 # "no-sign-selection" (11) or "unbounded" (31)
    duration_s = 10.0
    seed = 0
    noise = false
    [gains]                         # Theorem 1 checked
    kappa = 0.075
    rho = [4.2, 4.2, 1.74]
    gamma_max = [0.4, 0.4, 0.15]
    [initial]
    euler_deg = [-28.0, 13.0, -23.0]
    rates_deg_s = [0.0, 0.0, 0.0]
    height_m = 10.0
    [vehicle.ahrs]                  # overrides of the vehicle TOML, checked as that file
    float32 = false

An unknown key, a wrong type or an impossible value gives one line naming the file, the
key and the rule (:class:`ScenarioFileError`, exit code 2).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airframe.files import FileRefused, read_small_file
from airframe.vehicle import DEFAULT_VEHICLE_FILE, Vehicle, VehicleError, vehicle_from_dict
from autopilot.law import GainError, Gains
from mavlink_dialect.cliargs import UsageError
from sitl.batch import LAWS
from sitl.scenarios import Scenario

Vec3 = tuple[float, float, float]
_TOP = {"name", "description", "model", "law", "duration_s", "seed", "noise", "gains",
        "initial", "vehicle"}
_TABLES = {"gains": {"kappa", "rho", "gamma_max"},
           "initial": {"euler_deg", "rates_deg_s", "height_m"}}
_MODELS = ("quadrotor", "rigid-body")


class ScenarioFileError(UsageError):
    """A scenario file that cannot be flown: ``FILE: KEY: RULE``."""


@dataclass(frozen=True, slots=True)
class ScenarioFile:
    """A parsed scenario file: the scenario and how to fly it."""

    scenario: Scenario
    model: str | None
    law: str | None
    seed: int | None
    noise: bool | None
    gains: dict[str, Any]
    vehicle_overrides: dict[str, Any]
    path: Path

    def vehicle(self, base_file: str | Path | None = None) -> Vehicle:
        """The vehicle of ``base_file`` (default the paper's) with the file's overrides."""
        file = Path(base_file) if base_file is not None else DEFAULT_VEHICLE_FILE
        try:
            data = tomllib.loads(read_small_file(file).decode("utf-8"))
        except (OSError, FileRefused, UnicodeDecodeError, ValueError) as exc:
            raise VehicleError(f"cannot read vehicle file {file}: {exc}") from None
        try:
            return vehicle_from_dict(_merge(data, self.vehicle_overrides))
        except VehicleError as exc:
            raise ScenarioFileError(f"{self.path}: vehicle: {exc}") from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def looks_like_file(text: str) -> bool:
    """True when a scenario argument names a file rather than a built-in scenario."""
    return text.endswith(".toml") or "/" in text or Path(text).is_file()


def _number(path: Path, key: str, value: Any, *, positive: bool = False,
            nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(float(value)):
        raise ScenarioFileError(f"{path}: {key}: must be a finite number, got {value!r}")
    v = float(value)
    if positive and v <= 0.0:
        raise ScenarioFileError(f"{path}: {key}: must be > 0, got {v:g}")
    if nonnegative and v < 0.0:
        raise ScenarioFileError(f"{path}: {key}: must be >= 0, got {v:g}")
    return v


def _vec3(path: Path, key: str, value: Any) -> Vec3:
    if not isinstance(value, list) or len(value) != 3:
        raise ScenarioFileError(f"{path}: {key}: must be a list of 3 numbers, got {value!r}")
    a, b, c = (_number(path, f"{key}[{i}]", v) for i, v in enumerate(value))
    return (a, b, c)


def load_scenario_file(file: str | Path) -> ScenarioFile:
    """Read and check a scenario file; :class:`ScenarioFileError` names the key and rule."""
    path = Path(file)
    try:
        raw = read_small_file(path)
    except FileNotFoundError:
        raise ScenarioFileError(f"{path}: no such scenario file") from None
    except (OSError, FileRefused) as exc:
        raise ScenarioFileError(f"{path}: cannot read: {exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioFileError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except (ValueError, RecursionError) as exc:
        raise ScenarioFileError(f"{path}: not valid TOML: {exc}") from None
    for key in sorted(set(data) - _TOP):
        raise ScenarioFileError(f"{path}: {key}: unknown key (known: {', '.join(sorted(_TOP))})")
    for table, keys in _TABLES.items():
        value = data.get(table, {})
        if not isinstance(value, dict):
            raise ScenarioFileError(f"{path}: {table}: must be a table [{table}]")
        for key in sorted(set(value) - keys):
            raise ScenarioFileError(f"{path}: {table}.{key}: unknown key "
                                    f"(known: {', '.join(sorted(keys))})")
    name = data.get("name", path.stem)
    description = data.get("description", f"scenario file {path.name}")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str) or not value.isprintable() or len(value) > 200:
            raise ScenarioFileError(f"{path}: {key}: must be a printable string of at most "
                                    "200 characters")
    model = data.get("model")
    if model is not None and model not in _MODELS:
        raise ScenarioFileError(f"{path}: model: must be one of {', '.join(_MODELS)}, "
                                f"got {model!r}")
    law = data.get("law")
    if law is not None and law not in LAWS:
        raise ScenarioFileError(f"{path}: law: must be one of {', '.join(LAWS)}, got {law!r}")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                             or not 0 <= seed < 2**63):
        raise ScenarioFileError(f"{path}: seed: must be an integer >= 0, got {seed!r}")
    noise = data.get("noise")
    if noise is not None and not isinstance(noise, bool):
        raise ScenarioFileError(f"{path}: noise: must be true or false, got {noise!r}")
    duration = _number(path, "duration_s", data.get("duration_s", 10.0), positive=True)
    if duration > 3600.0:
        raise ScenarioFileError(f"{path}: duration_s: at most 3600 s, got {duration:g}")
    gains_t = data.get("gains", {})
    gains: dict[str, Any] = {}
    if "kappa" in gains_t:
        gains["kappa"] = _number(path, "gains.kappa", gains_t["kappa"])
    for key in ("rho", "gamma_max"):
        if key in gains_t:
            gains[key] = _vec3(path, f"gains.{key}", gains_t[key])
    try:
        scenario_gains(gains)
    except GainError as exc:
        raise ScenarioFileError(f"{path}: gains: {exc}") from None
    init = data.get("initial", {})
    euler = _vec3(path, "initial.euler_deg", init.get("euler_deg", [0.0, 0.0, 0.0]))
    rates = _vec3(path, "initial.rates_deg_s", init.get("rates_deg_s", [0.0, 0.0, 0.0]))
    height = _number(path, "initial.height_m", init.get("height_m", 10.0), nonnegative=True)
    vehicle = data.get("vehicle", {})
    if not isinstance(vehicle, dict):
        raise ScenarioFileError(f"{path}: vehicle: must be a table [vehicle]")
    scenario = Scenario(name=name, description=description, duration_s=duration,
                        init_euler_deg=euler, init_rates_deg_s=rates, altitude_m=height)
    return ScenarioFile(scenario, model, law, seed, noise, gains, vehicle, path)


def scenario_gains(values: dict[str, Any], kappa: float | None = None,
                   rho: Vec3 | None = None, gamma_max: Vec3 | None = None) -> Gains:
    """The paper's gains, then the file's, then the explicit ones (GainError on Theorem 1)."""
    paper = Gains.paper()
    return Gains(
        kappa=kappa if kappa is not None else values.get("kappa", paper.kappa),
        rho_rad_s=rho if rho is not None else values.get("rho", paper.rho_rad_s),
        gamma_max_nm=gamma_max if gamma_max is not None
        else values.get("gamma_max", paper.gamma_max_nm))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def scenario_toml(*, name: str, description: str, model: str, law: str, duration_s: float,
                  seed: int, gains: Gains, euler_deg: Vec3, rates_deg_s: Vec3,
                  height_m: float) -> str:
    """A scenario file that replays one Monte Carlo case (noise and float32 AHRS off)."""
    top = {"name": name, "description": description, "model": model, "law": law,
           "duration_s": float(duration_s), "seed": int(seed), "noise": False}
    lines = [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    lines += ["", "[gains]", f"kappa = {_toml_value(gains.kappa)}",
              f"rho = {_toml_value(list(gains.rho_rad_s))}",
              f"gamma_max = {_toml_value(list(gains.gamma_max_nm))}",
              "", "[initial]", f"euler_deg = {_toml_value([float(x) for x in euler_deg])}",
              f"rates_deg_s = {_toml_value([float(x) for x in rates_deg_s])}",
              f"height_m = {_toml_value(float(height_m))}",
              "", "# The Monte Carlo's law sees the true state: no AHRS noise, no float32.",
              "[vehicle.ahrs]", "float32 = false", ""]
    return "\n".join(lines)
