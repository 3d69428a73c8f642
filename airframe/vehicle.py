"""Vehicle description: the physical and sensor parameters of a simulated quadrotor.

The default is the paper's vehicle, ``airframe/vehicles/paper_quadrotor.toml``, where every
value carries its unit and its source.  :func:`load_vehicle` reads that format.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airframe.mixer import QuadrotorGeometry

DEFAULT_VEHICLE_FILE = Path(__file__).with_name("vehicles") / "paper_quadrotor.toml"

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


class VehicleError(ValueError):
    """A vehicle file that cannot be used."""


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

    def __post_init__(self) -> None:
        """Check that the parameters describe a physical vehicle."""
        j = np.asarray(self.inertia_kg_m2, dtype=float)
        if j.shape != (3, 3) or not np.all(np.isfinite(j)):
            raise VehicleError("inertia_kg_m2 must be a finite 3x3 matrix")
        if not np.allclose(j, j.T, rtol=0.0, atol=1e-12 * float(np.abs(j).max())):
            raise VehicleError("inertia_kg_m2 must be symmetric")
        if np.linalg.eigvalsh(j).min() <= 0.0:
            raise VehicleError("inertia_kg_m2 must be positive definite")
        for name in ("mass_kg", "gravity_m_s2", "motor_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise VehicleError(f"{name} must be a positive number, got {value}")
        if not (math.isfinite(self.rotor_inertia_kg_m2) and self.rotor_inertia_kg_m2 >= 0.0):
            raise VehicleError("rotor_inertia_kg_m2 must be >= 0")
        if self.physics_substeps < 1:
            raise VehicleError("physics_substeps must be >= 1")
        if not (math.isfinite(self.ahrs.rate_hz) and self.ahrs.rate_hz > 0.0):
            raise VehicleError("ahrs.rate_hz must be positive")
        if self.ahrs.latency_samples < 0:
            raise VehicleError("ahrs.latency_samples must be >= 0")
        if min(self.ahrs.rate_range_deg_s) <= 0.0:
            raise VehicleError("ahrs.rate_range_deg_s must be positive")

    @property
    def hover_thrust_n(self) -> float:
        """Weight m g (N): the thrust of section 5, T >= m g = 4.59 N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def control_period_s(self) -> float:
        """AHRS sample and control period (s), 1/76 s for the paper's vehicle."""
        return 1.0 / self.ahrs.rate_hz


def _vec3(value: Any, key: str) -> Vec3:
    if not isinstance(value, list) or len(value) != 3:
        raise VehicleError(f"{key} must be a list of 3 numbers")
    return (float(value[0]), float(value[1]), float(value[2]))


def vehicle_from_dict(data: dict[str, Any]) -> Vehicle:
    """Build a :class:`Vehicle` from the parsed TOML tables (see the default file)."""
    try:
        body, rotors = data["body"], data["rotors"]
        ahrs_t = data.get("ahrs", {})
        sim = data.get("simulation", {})
        inertia = body["inertia_kg_m2"]
        if not isinstance(inertia, list) or len(inertia) != 3:
            raise VehicleError("body.inertia_kg_m2 must be a 3x3 list")
        defaults = AhrsParams()
        ahrs = AhrsParams(
            rate_hz=float(ahrs_t.get("rate_hz", defaults.rate_hz)),
            attitude_noise_deg=float(ahrs_t.get("attitude_noise_deg", defaults.attitude_noise_deg)),
            rate_noise_deg_s=float(ahrs_t.get("rate_noise_deg_s", defaults.rate_noise_deg_s)),
            rate_bias_deg_s=_vec3(ahrs_t.get("rate_bias_deg_s", list(defaults.rate_bias_deg_s)),
                                  "ahrs.rate_bias_deg_s"),
            rate_range_deg_s=_vec3(
                ahrs_t.get("rate_range_deg_s", list(defaults.rate_range_deg_s)),
                "ahrs.rate_range_deg_s"),
            latency_samples=int(ahrs_t.get("latency_samples", defaults.latency_samples)),
            float32=bool(ahrs_t.get("float32", defaults.float32)),
        )
        return Vehicle(
            name=str(data.get("name", "vehicle")),
            mass_kg=float(body["mass_kg"]),
            gravity_m_s2=float(body.get("gravity_m_s2", 9.81)),
            inertia_kg_m2=tuple(_vec3(row, "body.inertia_kg_m2 row") for row in inertia),  # type: ignore[arg-type]
            geometry=QuadrotorGeometry(
                arm_length_m=float(rotors["arm_length_m"]),
                thrust_coeff_n_s2=float(rotors["thrust_coeff_n_s2"]),
                drag_coeff_nm_s2=float(rotors["drag_coeff_nm_s2"]),
                max_speed_rad_s=float(rotors["max_speed_rad_s"]),
            ),
            motor_time_constant_s=float(rotors["time_constant_s"]),
            rotor_inertia_kg_m2=float(rotors.get("rotor_inertia_kg_m2", 0.0)),
            ahrs=ahrs,
            physics_substeps=int(sim.get("physics_substeps", 1)),
        )
    except KeyError as exc:
        raise VehicleError(f"vehicle file lacks {exc.args[0]!r}") from exc
    except (TypeError, ValueError) as exc:
        if isinstance(exc, VehicleError):
            raise
        raise VehicleError(f"bad vehicle value: {exc}") from exc


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Read a vehicle TOML file; ``None`` reads the paper's vehicle."""
    file = Path(path) if path is not None else DEFAULT_VEHICLE_FILE
    try:
        with file.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise VehicleError(f"cannot read vehicle file {file}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise VehicleError(f"vehicle file {file} is not valid TOML: {exc}") from exc
    return vehicle_from_dict(data)
