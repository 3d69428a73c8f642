"""Barometer model: ISA static pressure at the vehicle's height, as PX4's simulated barometer.

For a sample taken at true height ``h`` above the home ground (m), ``j`` control periods
after the start of the noise sequence (``t = j T``)::

    p = ISA(HOME_ALT + h) + bias + drift t + n,      n ~ N(0, noise^2)     (Pa)
    p = resolution * round(p / resolution)           (quantisation, if resolution > 0)

with ``ISA`` :func:`autopilot.atmosphere.pressure_pa` and ``HOME_ALT`` the SITL home's
488 m AMSL (:data:`mavlink_dialect.constants.HOME_ALT_MM`), as PX4's ``sensor_baro_sim``
(1 Pa RMS white noise, no drift by default).  The temperature is the ISA temperature at
that altitude (no noise), the ``pressure_alt`` the altitude the ISA gives for ``p``, as
PX4's simulator fills HIL_SENSOR.

Rate: samples fall on the control-period grid, sample ``n`` at the first period ``j`` with
``j >= n f_c / f_b`` (``f_b`` the barometer rate, ``f_c`` the control rate), the first at
``j = 0``; at ``f_b = f_c`` (the default) every period.  Noise comes from a seeded
:class:`numpy.random.Generator`, one value per sample taken (drawn in blocks, the same
values in the same order): the same seed gives the same samples.  No clock, no I/O: the
caller calls :meth:`Baro.step` once per control period.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airframe.vehicle import BaroParams
from autopilot import atmosphere
from mavlink_dialect.constants import HOME_ALT_MM

HOME_ALT_M = HOME_ALT_MM / 1000.0
"""Altitude of the home ground above mean sea level (m)."""
_EPS = 1e-9  # rounding of j f_b / f_c on the grid
_BLOCK = 256  # noise values drawn at once (one draw of N costs about one of 1)


class BaroSample(NamedTuple):
    """One barometer output: static pressure (Pa), temperature (deg C), pressure altitude (m)."""

    pressure_pa: float
    temperature_c: float
    pressure_alt_m: float


def true_pressure_pa(height_m: float) -> float:
    """ISA static pressure (Pa) at ``height_m`` above the home ground."""
    return atmosphere.pressure_pa(HOME_ALT_M + height_m)


def sample_index(j: int, rate_hz: float, control_rate_hz: float) -> int:
    """Index of the last barometer sample due at control period ``j`` (0 at ``j = 0``)."""
    return math.floor(j * rate_hz / control_rate_hz + _EPS)


def due(j: int, rate_hz: float, control_rate_hz: float) -> bool:
    """True when a barometer sample is taken at control period ``j`` of the sequence."""
    return j == 0 or (sample_index(j, rate_hz, control_rate_hz)
                      > sample_index(j - 1, rate_hz, control_rate_hz))


def measure(params: BaroParams, height_m: float, t_s: float, noise: float) -> BaroSample:
    """The sample at true ``height_m`` (m), ``t_s`` into the sequence, with ``noise`` (Pa)."""
    alt = HOME_ALT_M + height_m
    p = atmosphere.pressure_pa(alt) + params.bias_pa + params.drift_pa_s * t_s + noise
    step = params.resolution_pa
    if step > 0.0:
        p = step * round(p / step)
    return BaroSample(p, atmosphere.temperature_c(alt), atmosphere.altitude_m(p))


class Baro:
    """A sampled barometer: one call of :meth:`step` per control period."""

    def __init__(self, params: BaroParams, rng: np.random.Generator,
                 control_rate_hz: float) -> None:
        if not 0.0 < params.rate_hz <= control_rate_hz:
            raise ValueError(f"barometer rate {params.rate_hz:g} Hz must be in "
                             f"(0, {control_rate_hz:g}] Hz, the control rate")
        self.params = params
        self.control_rate_hz = control_rate_hz
        self._rng = rng
        self.periods = 0
        """Control periods stepped since the start of the sequence."""
        self._noise: list[float] = []  # standard normal draws, in reverse order

    def due(self) -> bool:
        """True when the next :meth:`step` takes a sample."""
        return due(self.periods, self.params.rate_hz, self.control_rate_hz)

    def step(self, height_m: float) -> BaroSample | None:
        """The sample of true ``height_m`` (m) if one is due this period, else None."""
        j = self.periods
        taken = self.due()
        self.periods = j + 1
        if not taken:
            return None
        params = self.params
        sigma = params.noise_pa
        noise = sigma * self._draw() if sigma > 0.0 else 0.0
        return measure(params, height_m, j / self.control_rate_hz, noise)

    def _draw(self) -> float:
        """The generator's next standard normal, drawn in blocks: the same numbers in order."""
        if not self._noise:
            self._noise = self._rng.standard_normal(_BLOCK).tolist()
            self._noise.reverse()
        return self._noise.pop()
