"""The International Standard Atmosphere (ISA) troposphere: pressure against altitude.

The one place of this fact for the barometer model (:mod:`sitl`) and the height
estimate (:mod:`autopilot`).  Below 11 km (ICAO Doc 7488, ISO 2533), with the
temperature falling linearly at ``LAPSE_RATE_K_M`` from ``SEA_LEVEL_TEMPERATURE_K``::

    p(h) = p0 (1 - L h / T0) ** (g0 M / (R L))          (barometric formula)
    h(p) = T0 / L (1 - (p / p0) ** (R L / (g0 M)))      (its inverse)

PX4 computes the barometric altitude the same way (``PX4_ISA_*`` constants of
``lib/atmosphere``).  Altitudes are geopotential metres above mean sea level.
"""

from __future__ import annotations

SEA_LEVEL_PRESSURE_PA = 101_325.0
SEA_LEVEL_TEMPERATURE_K = 288.15
LAPSE_RATE_K_M = 0.0065
GRAVITY_M_S2 = 9.80665
MOLAR_MASS_KG_MOL = 0.0289644
GAS_CONSTANT_J_MOL_K = 8.31446
KELVIN_0C = 273.15

_EXPONENT = GRAVITY_M_S2 * MOLAR_MASS_KG_MOL / (GAS_CONSTANT_J_MOL_K * LAPSE_RATE_K_M)


def pressure_pa(altitude_m: float) -> float:
    """Static pressure (Pa) at ``altitude_m`` above mean sea level."""
    return SEA_LEVEL_PRESSURE_PA * (
        1.0 - LAPSE_RATE_K_M * altitude_m / SEA_LEVEL_TEMPERATURE_K) ** _EXPONENT


def altitude_m(pressure: float) -> float:
    """Altitude (m above mean sea level) at which the static pressure is ``pressure`` (Pa)."""
    return SEA_LEVEL_TEMPERATURE_K / LAPSE_RATE_K_M * (
        1.0 - (pressure / SEA_LEVEL_PRESSURE_PA) ** (1.0 / _EXPONENT))


def temperature_c(altitude_m: float) -> float:
    """Air temperature (deg C) at ``altitude_m`` above mean sea level."""
    return SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * altitude_m - KELVIN_0C
