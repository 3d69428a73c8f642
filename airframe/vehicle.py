"""Vehicle description: the physical and sensor parameters of a simulated quadrotor.

Tables: ``[body]``, ``[rotors]``, ``[ahrs]``, ``[baro]`` (optional: PX4's simulated
barometer by default, :class:`BaroParams`), ``[simulation]``.

The default is the paper's vehicle, ``airframe/vehicles/paper_quadrotor.toml``, where every
value carries its unit and its source.  :func:`load_vehicle` reads that format.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airframe.files import FileRefused, read_small_file
from airframe.mixer import QuadrotorGeometry

DEFAULT_VEHICLE_FILE = Path(__file__).with_name("vehicles") / "paper_quadrotor.toml"

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


class VehicleError(ValueError):
    """A vehicle file that cannot be used."""


def _finite_3x3(m: Iterable[Iterable[float]]) -> list[list[float]]:
    """*m* as a 3x3 list of finite floats (any nested sequence or array), or VehicleError."""
    try:
        rows = [[float(x) for x in row] for row in m]
    except (TypeError, ValueError):
        rows = []
    if len(rows) != 3 or any(len(row) != 3 for row in rows) or not all(
        math.isfinite(x) for row in rows for x in row
    ):
        raise VehicleError("body.inertia_kg_m2 must be a finite 3x3 matrix")
    return rows


def symmetric_eigenvalues(m: list[list[float]]) -> tuple[float, float, float]:
    """Eigenvalues, ascending, of the symmetric 3x3 *m* (its lower triangle is used).

    Cyclic Jacobi rotations (Golub & Van Loan, Matrix Computations, sec. 8.5) on floats:
    accurate to a few ulps of the matrix norm, like LAPACK's ``syevd`` behind
    ``numpy.linalg.eigvalsh``, without importing numpy for one check at start.
    """
    # Scaled to its largest entry (Jacobi's rotations do not depend on the scale): no
    # overflow of the squares below for huge entries, no underflow to 0 for tiny ones.
    scale = max(abs(m[r][c]) for r in range(3) for c in range(r + 1))
    if scale == 0.0:
        return 0.0, 0.0, 0.0
    a = [[m[max(r, c)][min(r, c)] / scale for c in range(3)] for r in range(3)]
    for _ in range(60):  # quadratic convergence: a handful of sweeps in practice
        off = a[0][1] ** 2 + a[0][2] ** 2 + a[1][2] ** 2
        if off <= (2.2e-16 * 2.2e-16) * (a[0][0] ** 2 + a[1][1] ** 2 + a[2][2] ** 2):
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if a[p][q] == 0.0:
                continue
            theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q])
            t = math.copysign(1.0, theta) / (abs(theta) + math.hypot(theta, 1.0))
            c = 1.0 / math.hypot(t, 1.0)
            s = t * c
            for k in range(3):  # a <- a P, then P^T a: a[p][q] becomes zero
                a[k][p], a[k][q] = c * a[k][p] - s * a[k][q], s * a[k][p] + c * a[k][q]
            for k in range(3):
                a[p][k], a[q][k] = c * a[p][k] - s * a[q][k], s * a[p][k] + c * a[q][k]
    low, mid, high = sorted(a[i][i] * scale for i in range(3))
    return low, mid, high


MAX_LATENCY_S = 0.5
"""Longest AHRS latency (s): half a second of delay leaves no attitude loop stable."""

RANGES: dict[str, tuple[float, float, str]] = {
    "body.mass_kg": (0.01, 100.0, "a 10 g micro quadrotor to a 100 kg heavy-lift one"),
    "body.gravity_m_s2": (1.0, 30.0, "the Moon's 1.62 to Jupiter's 24.8 m/s^2"),
    "rotors.arm_length_m": (0.01, 5.0, "1 cm to 5 m from the centre of mass"),
    "rotors.thrust_coeff_n_s2": (1e-12, 1.0, "positive, below any real propeller's 1 N s^2"),
    "rotors.drag_coeff_nm_s2": (1e-14, 1.0, "positive, below any real propeller's 1 N m s^2"),
    "rotors.max_speed_rad_s": (1.0, 1e4, "up to about 95,000 rpm"),
    "rotors.time_constant_s": (1e-4, 1.0, "a motor lag of 0.1 ms to 1 s"),
    "rotors.rotor_inertia_kg_m2": (0.0, 1.0, "zero (ignored) to a large rotor's 1 kg m^2"),
    "ahrs.rate_hz": (10.0, 1000.0, "below 10 Hz no loop can follow a quadrotor's tens of ms "
                     "dynamics; above 1 kHz beyond any AHRS's output rate"),
    "ahrs.attitude_noise_deg": (0.0, 10.0, "above 10 deg 1-sigma no AHRS is usable"),
    "ahrs.rate_noise_deg_s": (0.0, 10.0, "above 10 deg/s 1-sigma no rate gyro is usable"),
    "ahrs.rate_range_deg_s": (10.0, 5000.0, "MEMS gyros measure +-10 to +-4000 deg/s"),
    "simulation.physics_substeps": (1, 100, "one RK4 step is already within 2e-5 rad"),
    "baro.rate_hz": (1.0, 1000.0, "below 1 Hz no height loop can use it; at most the AHRS "
                     "rate, since samples fall on the control-period grid"),
    "baro.noise_pa": (0.0, 1000.0, "above 10 hPa (about 85 m) 1-sigma no barometer is usable"),
    "baro.bias_pa": (-5000.0, 5000.0, "+-50 hPa: the sea-level pressure of weather "
                     "(950..1050 hPa) plus a sensor offset"),
    "baro.resolution_pa": (0.0, 1000.0, "0 (none) to 10 hPa, coarser than any altimeter"),
    "baro.drift_pa_s": (-1.0, 1.0, "+-1 Pa/s (about 0.08 m/s of height), 36 times a fast "
                        "weather change of 1 hPa/h"),
}
"""Documented range of each numeric key: ``(lowest, highest, reason)``."""


@dataclass(frozen=True, slots=True)
class AhrsParams:
    """AHRS model parameters (3DM-G of section 5); see :mod:`sitl.ahrs`."""

    rate_hz: float = 76.0
    attitude_noise_deg: float = 0.2
    rate_noise_deg_s: float = 0.6
    rate_bias_deg_s: Vec3 = (0.0, 0.0, 0.0)
    rate_range_deg_s: Vec3 = (300.0, 300.0, 300.0)
    latency_samples: int = 0
    float32: bool = True

    def without_noise(self) -> AhrsParams:
        """The same sensor with no noise and no bias (saturation, latency and float32 kept)."""
        return dataclasses.replace(
            self, attitude_noise_deg=0.0, rate_noise_deg_s=0.0, rate_bias_deg_s=(0.0, 0.0, 0.0)
        )


@dataclass(frozen=True, slots=True)
class BaroParams:
    """Barometer model parameters (see :mod:`sitl.baro`): rate, white noise, bias, drift, step.

    Defaults: PX4's simulated barometer (``sensor_baro_sim``: 1 Pa RMS white noise, no drift,
    no offset) sampled every control period, without quantisation.
    """

    rate_hz: float = 76.0
    noise_pa: float = 1.0
    bias_pa: float = 0.0
    resolution_pa: float = 0.0
    drift_pa_s: float = 0.0

    def without_noise(self) -> BaroParams:
        """The same sensor with no noise, bias or drift (rate and quantisation kept)."""
        return dataclasses.replace(self, noise_pa=0.0, bias_pa=0.0, drift_pa_s=0.0)


@dataclass(frozen=True, slots=True)
class Vehicle:
    """A quadrotor: body, rotors, AHRS and integration settings (SI units)."""

    name: str
    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: Mat3
    geometry: QuadrotorGeometry
    motor_time_constant_s: float
    rotor_inertia_kg_m2: float
    ahrs: AhrsParams
    physics_substeps: int = 1
    baro: BaroParams = BaroParams()

    def __post_init__(self) -> None:
        """Check that the parameters describe a physical vehicle (the ranges of :data:`RANGES`)."""
        j = _finite_3x3(self.inertia_kg_m2)
        atol = 1e-12 * max(abs(x) for row in j for x in row)
        if any(abs(j[r][c] - j[c][r]) > atol for r in range(3) for c in range(r)):
            raise VehicleError("body.inertia_kg_m2 must be symmetric")
        eig = symmetric_eigenvalues(j)
        if eig[0] <= 0.0:
            raise VehicleError("body.inertia_kg_m2 must be positive definite")
        if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
            raise VehicleError("body.inertia_kg_m2 breaks the triangle inequality of a rigid "
                               f"body's principal moments ({eig[0]:g} + {eig[1]:g} < {eig[2]:g})")
        g, a = self.geometry, self.ahrs
        for key, value in (("body.mass_kg", self.mass_kg),
                           ("body.gravity_m_s2", self.gravity_m_s2),
                           ("rotors.arm_length_m", g.arm_length_m),
                           ("rotors.thrust_coeff_n_s2", g.thrust_coeff_n_s2),
                           ("rotors.drag_coeff_nm_s2", g.drag_coeff_nm_s2),
                           ("rotors.max_speed_rad_s", g.max_speed_rad_s),
                           ("rotors.time_constant_s", self.motor_time_constant_s),
                           ("rotors.rotor_inertia_kg_m2", self.rotor_inertia_kg_m2),
                           ("ahrs.rate_hz", a.rate_hz),
                           ("ahrs.attitude_noise_deg", a.attitude_noise_deg),
                           ("ahrs.rate_noise_deg_s", a.rate_noise_deg_s),
                           *((f"ahrs.rate_range_deg_s[{i}]", v)
                             for i, v in enumerate(a.rate_range_deg_s)),
                           ("simulation.physics_substeps", self.physics_substeps),
                           ("baro.rate_hz", self.baro.rate_hz),
                           ("baro.noise_pa", self.baro.noise_pa),
                           ("baro.bias_pa", self.baro.bias_pa),
                           ("baro.resolution_pa", self.baro.resolution_pa),
                           ("baro.drift_pa_s", self.baro.drift_pa_s)):
            _check_range(key, value)
        if self.baro.rate_hz > a.rate_hz:
            raise VehicleError(f"baro.rate_hz = {self.baro.rate_hz:g} is above ahrs.rate_hz = "
                               f"{a.rate_hz:g}: barometer samples fall on the control periods")
        for i, (bias, top) in enumerate(zip(a.rate_bias_deg_s, a.rate_range_deg_s,
                                            strict=True)):
            if not (math.isfinite(bias) and abs(bias) < top):
                raise VehicleError(f"ahrs.rate_bias_deg_s[{i}] = {bias} must be finite and "
                                   f"within the gyro range +-{top:g} deg/s")
        max_latency = int(a.rate_hz * MAX_LATENCY_S)
        if not 0 <= a.latency_samples <= max_latency:
            raise VehicleError(f"ahrs.latency_samples = {a.latency_samples} is outside "
                               f"[0, {max_latency}] (at most {MAX_LATENCY_S:g} s of delay)")
        if g.max_thrust_n <= self.hover_thrust_n:
            raise VehicleError(f"the rotors cannot lift the vehicle: maximum thrust "
                               f"{g.max_thrust_n:.3g} N <= weight {self.hover_thrust_n:.3g} N")

    @property
    def hover_thrust_n(self) -> float:
        """Weight m g (N): the thrust of section 5, T >= m g = 4.59 N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def control_period_s(self) -> float:
        """AHRS sample and control period (s), 1/76 s for the paper's vehicle."""
        return 1.0 / self.ahrs.rate_hz


def _check_range(key: str, value: float) -> None:
    lo, hi, why = RANGES[key.split("[")[0]]
    if not (math.isfinite(value) and lo <= value <= hi):
        raise VehicleError(f"{key} = {value} is outside [{lo:g}, {hi:g}]: {why}")


_TABLES = {
    "body": {"mass_kg", "gravity_m_s2", "inertia_kg_m2"},
    "rotors": {"arm_length_m", "thrust_coeff_n_s2", "drag_coeff_nm_s2", "max_speed_rad_s",
               "time_constant_s", "rotor_inertia_kg_m2"},
    "ahrs": {f.name for f in dataclasses.fields(AhrsParams)},
    "simulation": {"physics_substeps"},
    "baro": {f.name for f in dataclasses.fields(BaroParams)},
}
_REQUIRED = {"body": {"mass_kg", "inertia_kg_m2"},
             "rotors": _TABLES["rotors"] - {"rotor_inertia_kg_m2"}}


class _Table:
    """One TOML table with typed getters that name the key in their errors."""

    def __init__(self, data: dict[str, Any], name: str) -> None:
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise VehicleError(f"{name} must be a table ([{name}]), got {_kind(value)}")
        unknown = sorted(set(value) - _TABLES[name])
        if unknown:
            raise VehicleError(f"{name}.{unknown[0]} is not a known key")
        for key in sorted(_REQUIRED.get(name, set()) - set(value)):
            raise VehicleError(f"{name}.{key} is missing")
        self.name, self.data = name, value

    def number(self, key: str, default: float | None = None) -> float:
        return _number(self.data.get(key, default), f"{self.name}.{key}")

    def integer(self, key: str, default: int) -> int:
        value = self.data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise VehicleError(f"{self.name}.{key} must be an integer, got {_kind(value)}")
        if abs(value) > 2**31:
            raise VehicleError(f"{self.name}.{key} = {value} is out of range")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise VehicleError(f"{self.name}.{key} must be true or false, got {_kind(value)}")
        return value

    def vec3(self, key: str, default: Vec3 | None = None) -> Vec3:
        return _vec3(self.data.get(key, default), f"{self.name}.{key}")


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise VehicleError(f"{key} must be a number, got {_kind(value)}")
    try:
        return float(value)
    except OverflowError:
        raise VehicleError(f"{key} is beyond the float range") from None


def _vec3(value: Any, key: str) -> Vec3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise VehicleError(f"{key} must be a list of 3 numbers, got {_kind(value)}")
    return (_number(value[0], f"{key}[0]"), _number(value[1], f"{key}[1]"),
            _number(value[2], f"{key}[2]"))


def _kind(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 30 else text[:27] + '...'}"


def vehicle_from_dict(data: dict[str, Any]) -> Vehicle:
    """Build a :class:`Vehicle` from the parsed TOML tables (see the default file).

    Every key is checked: its type (a table where a table is expected, numbers, integers,
    booleans), that it is known, and its range (:data:`RANGES`); the error names the key.
    """
    if not isinstance(data, dict):
        raise VehicleError("a vehicle file is a TOML document of tables")
    unknown = sorted(set(data) - {"name", *_TABLES})
    if unknown:
        raise VehicleError(f"{unknown[0]} is not a known key (tables: {', '.join(_TABLES)})")
    name = data.get("name", "vehicle")
    if not isinstance(name, str) or not 0 < len(name) <= 64 or not name.isprintable():
        raise VehicleError("name must be a string of 1..64 printable characters")
    body, rotors = _Table(data, "body"), _Table(data, "rotors")
    ahrs_t, sim = _Table(data, "ahrs"), _Table(data, "simulation")
    baro_t, db = _Table(data, "baro"), BaroParams()
    baro = BaroParams(**{f.name: baro_t.number(f.name, getattr(db, f.name))
                         for f in dataclasses.fields(BaroParams)})
    inertia = body.data["inertia_kg_m2"]
    if not isinstance(inertia, list) or len(inertia) != 3:
        raise VehicleError("body.inertia_kg_m2 must be a 3x3 list")
    rows = tuple(_vec3(row, f"body.inertia_kg_m2[{i}]") for i, row in enumerate(inertia))
    d = AhrsParams()
    ahrs = AhrsParams(
        rate_hz=ahrs_t.number("rate_hz", d.rate_hz),
        attitude_noise_deg=ahrs_t.number("attitude_noise_deg", d.attitude_noise_deg),
        rate_noise_deg_s=ahrs_t.number("rate_noise_deg_s", d.rate_noise_deg_s),
        rate_bias_deg_s=ahrs_t.vec3("rate_bias_deg_s", d.rate_bias_deg_s),
        rate_range_deg_s=ahrs_t.vec3("rate_range_deg_s", d.rate_range_deg_s),
        latency_samples=ahrs_t.integer("latency_samples", d.latency_samples),
        float32=ahrs_t.boolean("float32", d.float32),
    )
    try:
        geometry = QuadrotorGeometry(
            arm_length_m=rotors.number("arm_length_m"),
            thrust_coeff_n_s2=rotors.number("thrust_coeff_n_s2"),
            drag_coeff_nm_s2=rotors.number("drag_coeff_nm_s2"),
            max_speed_rad_s=rotors.number("max_speed_rad_s"),
        )
    except VehicleError:
        raise
    except ValueError as exc:
        raise VehicleError(f"rotors.{exc}") from None
    return Vehicle(
        name=name,
        mass_kg=body.number("mass_kg"),
        gravity_m_s2=body.number("gravity_m_s2", 9.81),
        inertia_kg_m2=tuple(rows),  # type: ignore[arg-type]
        geometry=geometry,
        motor_time_constant_s=rotors.number("time_constant_s"),
        rotor_inertia_kg_m2=rotors.number("rotor_inertia_kg_m2", 0.0),
        ahrs=ahrs,
        physics_substeps=sim.integer("physics_substeps", 1),
        baro=baro,
    )


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Read a vehicle TOML file; ``None`` reads the paper's vehicle.

    Any content, file type or size gives one :class:`VehicleError` line naming the file
    (and the key): a missing or unreadable file, a FIFO or a device (refused without being
    opened), more than 1 MiB (:func:`airframe.files.read_small_file`), bytes that are not
    UTF-8, invalid TOML, or a value :func:`vehicle_from_dict` refuses.
    """
    file = Path(path) if path is not None else DEFAULT_VEHICLE_FILE
    try:
        raw = read_small_file(file)
    except FileNotFoundError:
        raise VehicleError(f"cannot read vehicle file {file}: no such file") from None
    except FileRefused as exc:
        raise VehicleError(f"cannot read vehicle file {file}: {exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise VehicleError(f"vehicle file {file} is not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise VehicleError(f"vehicle file {file} is not valid TOML: nested too deeply") from None
    except ValueError as exc:  # TOMLDecodeError, and the int digit limit
        raise VehicleError(f"vehicle file {file} is not valid TOML: {exc}") from None
    try:
        return vehicle_from_dict(data)
    except VehicleError as exc:
        raise VehicleError(f"vehicle file {file}: {exc}") from None
