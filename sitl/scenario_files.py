"""Scenario files (TOML): one format for ``sitl simulate``, ``gcs fly`` and ``gcs regress``.

The five built-in scenarios are such files, shipped in ``sitl/scenario_library``.

Every key, its type, unit, default and rule: ``docs/scenario_files.md``.  In short::

    name = "roll-step-with-push"      # default: the file's stem
    description = "..."
    model = "quadrotor"               # or "rigid-body"; default: the command line's
    law = "bounded"                   # "no-sign-selection" (11) or "unbounded" (31)
    duration_s = 12.0
    seed = 3                          # 0 <= seed < 2**48
    noise = true
    test_stand = false                # true: translation locked (quadrotor only)
    rate_range_deg_s = [250.0, 250.0, 250.0]   # rate-gyro range (Corollary 2)
    [vehicle]                         # overrides of the vehicle TOML, checked as that file
    [gains]                           # kappa, rho, gamma_max (Theorem 1 checked)
    [initial]                         # euler_deg, rates_deg_s, height_m
    [[reference]]                     # sitl.reference_profile
    [[disturbance]]                   # at_s, duration_s, torque_nm, force_n, frame
    [expect]                          # sitl.expectations

An unknown key, a wrong type or an impossible value gives one line naming the file, the
key and the rule (:class:`ScenarioFileError`, exit code 2).  The Monte Carlo writes its
worst cases in this form (:func:`scenario_toml`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airframe.capability import Capability
from airframe.files import FileRefused, read_small_file
from airframe.toml_text import toml_value
from airframe.vehicle import (
    DEFAULT_VEHICLE_FILE,
    Vehicle,
    VehicleError,
    load_vehicle,
    vehicle_from_dict,
)
from autopilot.law import GainError, Gains
from mavlink_dialect.cliargs import UsageError
from mavlink_dialect.constants import (
    SIM_RESET_ANGLES_DEG,
    SIM_RESET_MAX_HEIGHT_M,
    SIM_RESET_MAX_RATE_DEG_S,
)
from sitl import scenario_tables as tables
from sitl.expectations import Expect, ExpectError
from sitl.scenario_tables import TableError
from sitl.scenarios import Scenario

Vec3 = tuple[float, float, float]
_TOP = {"name", "description", "model", "law", "duration_s", "seed", "noise", "test_stand",
        "rate_range_deg_s", "gains", "initial", "vehicle", "reference", "disturbance",
        "expect"}
_TABLES = {"gains": {"kappa", "rho", "gamma_max"},
           "initial": {"euler_deg", "rates_deg_s", "height_m"}}
_MODELS = ("quadrotor", "rigid-body")
SEED_LIMIT = 2**48
"""Seeds in files are below this: the ground station sends one in two 24-bit halves."""
LIBRARY = Path(__file__).resolve().parent / "scenario_library"
"""The built-in scenario files, shipped as package data."""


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
    expect: Expect = Expect()

    def vehicle(self, base_file: str | Path | None = None) -> Vehicle:
        """The vehicle of ``base_file`` (default the paper's) with the file's overrides.

        The disturbances are checked against it as ``sitl serve`` checks a BA_DISTURBANCE
        (:meth:`airframe.capability.Capability.disturbance_reason`).
        """
        file = Path(base_file) if base_file is not None else DEFAULT_VEHICLE_FILE
        if not self.vehicle_overrides:
            vehicle = load_vehicle(file)  # its errors name the vehicle file alone
        else:
            try:
                vehicle = vehicle_from_dict(self.vehicle_data(base_file))
            except VehicleError as exc:
                raise ScenarioFileError(f"{self.path}: vehicle: {exc}") from None
        capability = Capability.of(vehicle)
        for i, d in enumerate(self.scenario.disturbances):
            reason = capability.disturbance_reason(d.torque_nm, d.force_n, d.duration_s)
            if reason is not None:
                raise ScenarioFileError(f"{self.path}: disturbance[{i + 1}]: {reason}")
        return vehicle


    def vehicle_data(self, base_file: str | Path | None = None) -> dict[str, Any]:
        """The TOML data of ``base_file`` (default the paper's) with the overrides merged in.

        Not checked (:meth:`vehicle` checks it); VehicleError when it cannot be read.
        """
        file = Path(base_file) if base_file is not None else DEFAULT_VEHICLE_FILE
        try:
            data = tomllib.loads(read_small_file(file).decode("utf-8"))
        except (OSError, FileRefused, UnicodeDecodeError, ValueError) as exc:
            raise VehicleError(f"cannot read vehicle file {file}: {exc}") from None
        return _merge(data, self.vehicle_overrides)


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


def builtin_files() -> dict[str, Path]:
    """The built-in scenarios: name -> shipped file (``sitl/scenario_library/NAME.toml``)."""
    return {p.stem: p for p in sorted(LIBRARY.glob("*.toml"))}


def builtin_scenarios() -> dict[str, Scenario]:
    """The built-in scenarios by name, loaded from :func:`builtin_files`."""
    return {name: load_scenario_file(path).scenario for name, path in builtin_files().items()}


def resolve_scenario(text: str) -> ScenarioFile:
    """A built-in scenario's name (e.g. ``paper-stabilization``) or a scenario file's path."""
    files = builtin_files()
    if text in files:
        return load_scenario_file(files[text])
    if not looks_like_file(text):
        raise ScenarioFileError(f"{text}: neither a built-in scenario ({', '.join(files)}) "
                                "nor a scenario file (.toml)")
    return load_scenario_file(text)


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
    try:
        return _parse(path, data)
    except TableError as exc:
        raise ScenarioFileError(f"{path}: {exc}") from None
    except ExpectError as exc:
        raise ScenarioFileError(f"{path}: {exc}") from None


def _parse(path: Path, data: dict[str, Any]) -> ScenarioFile:
    for key in sorted(set(data) - _TOP):
        raise ScenarioFileError(f"{path}: {key}: unknown key (known: {', '.join(sorted(_TOP))})")
    for name, keys in _TABLES.items():
        tables.table(name, data.get(name, {}), keys)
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
    if law is not None:
        from sitl.batch import LAWS  # numpy: only for a file that names a law

        if law not in LAWS:
            raise ScenarioFileError(f"{path}: law: must be one of {', '.join(LAWS)}, "
                                    f"got {law!r}")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                             or not 0 <= seed < SEED_LIMIT):
        raise ScenarioFileError(f"{path}: seed: must be an integer 0 <= seed < 2**48, "
                                f"got {seed!r}")
    flags = {}
    for key in ("noise", "test_stand"):
        flags[key] = data.get(key)
        if flags[key] is not None and not isinstance(flags[key], bool):
            raise ScenarioFileError(f"{path}: {key}: must be true or false, got {flags[key]!r}")
    if flags["test_stand"] and model == "rigid-body":
        raise ScenarioFileError(f"{path}: test_stand: locks the quadrotor's translation; the "
                                "rigid body has none (give one of test_stand, model = "
                                "\"rigid-body\")")
    duration = tables.number("duration_s", data.get("duration_s", 10.0), positive=True)
    if duration > 3600.0:
        raise ScenarioFileError(f"{path}: duration_s: at most 3600 s, got {duration:g}")
    rate_range = None
    if "rate_range_deg_s" in data:
        rate_range = tables.vec3("rate_range_deg_s", data["rate_range_deg_s"], positive=True)
    gains_t = data.get("gains", {})
    gains: dict[str, Any] = {}
    if "kappa" in gains_t:
        gains["kappa"] = tables.number("gains.kappa", gains_t["kappa"])
    for key in ("rho", "gamma_max"):
        if key in gains_t:
            gains[key] = tables.vec3(f"gains.{key}", gains_t[key])
    try:
        scenario_gains(gains)
    except GainError as exc:
        raise ScenarioFileError(f"{path}: gains: {exc}") from None
    init = data.get("initial", {})
    euler = tables.vec3("initial.euler_deg", init.get("euler_deg", [0.0, 0.0, 0.0]))
    rates = tables.vec3("initial.rates_deg_s", init.get("rates_deg_s", [0.0, 0.0, 0.0]))
    height = tables.number("initial.height_m", init.get("height_m", 10.0), nonnegative=True)
    _check_initial(path, euler, rates, height)
    vehicle = data.get("vehicle", {})
    if not isinstance(vehicle, dict):
        raise ScenarioFileError(f"{path}: vehicle: must be a table [vehicle]")
    reference = tables.reference(data.get("reference", []), duration)
    pushes = tables.disturbances(data.get("disturbance", []), duration)
    expect_t = data.get("expect", {})
    if not isinstance(expect_t, dict):
        raise ScenarioFileError(f"{path}: expect: must be a table [expect]")
    expect = Expect.from_table(expect_t)
    scenario = Scenario(name=name, description=description, duration_s=duration,
                        init_euler_deg=euler, init_rates_deg_s=rates, reference=reference,
                        disturbances=pushes, rate_range_deg_s=rate_range, altitude_m=height,
                        test_stand=bool(flags["test_stand"]))
    return ScenarioFile(scenario, model, law, seed, flags["noise"], gains, vehicle, path,
                        expect)


def _check_initial(path: Path, euler: Vec3, rates: Vec3, height: float) -> None:
    """The limits of MAV_CMD_BA_SIM_RESET, so a file flies over MAVLink as in process."""
    for i, ((name, top), value) in enumerate(zip(SIM_RESET_ANGLES_DEG, euler, strict=True)):
        if abs(value) > top:
            raise ScenarioFileError(f"{path}: initial.euler_deg[{i}]: the {name} must be within "
                                    f"+-{top:g} deg, got {value:g}")
    for i, value in enumerate(rates):
        if abs(value) > SIM_RESET_MAX_RATE_DEG_S:
            raise ScenarioFileError(f"{path}: initial.rates_deg_s[{i}]: must be within "
                                    f"+-{SIM_RESET_MAX_RATE_DEG_S:g} deg/s, got {value:g}")
    if height > SIM_RESET_MAX_HEIGHT_M:
        raise ScenarioFileError(f"{path}: initial.height_m: at most {SIM_RESET_MAX_HEIGHT_M:g} m, "
                                f"got {height:g}")


def scenario_gains(values: dict[str, Any], kappa: float | None = None,
                   rho: Vec3 | None = None, gamma_max: Vec3 | None = None) -> Gains:
    """The paper's gains, then the file's, then the explicit ones (GainError on Theorem 1)."""
    paper = Gains.paper()
    return Gains(
        kappa=kappa if kappa is not None else values.get("kappa", paper.kappa),
        rho_rad_s=rho if rho is not None else values.get("rho", paper.rho_rad_s),
        gamma_max_nm=gamma_max if gamma_max is not None
        else values.get("gamma_max", paper.gamma_max_nm))


def scenario_toml(*, name: str, description: str, model: str, law: str, duration_s: float,
                  seed: int, gains: Gains, euler_deg: Vec3, rates_deg_s: Vec3,
                  height_m: float) -> str:
    """A scenario file that replays one Monte Carlo case (noise and float32 AHRS off)."""
    top = {"name": name, "description": description, "model": model, "law": law,
           "duration_s": float(duration_s), "seed": int(seed), "noise": False}
    lines = [f"{k} = {toml_value(v)}" for k, v in top.items()]
    lines += ["", "[gains]", f"kappa = {toml_value(gains.kappa)}",
              f"rho = {toml_value(list(gains.rho_rad_s))}",
              f"gamma_max = {toml_value(list(gains.gamma_max_nm))}",
              "", "[initial]", f"euler_deg = {toml_value([float(x) for x in euler_deg])}",
              f"rates_deg_s = {toml_value([float(x) for x in rates_deg_s])}",
              f"height_m = {toml_value(float(height_m))}",
              "", "# The Monte Carlo's law sees the true state: no AHRS noise, no float32.",
              "[vehicle.ahrs]", "float32 = false", ""]
    return "\n".join(lines)
