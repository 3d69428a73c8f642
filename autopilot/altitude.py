"""Height and climb rate from the barometer: a third-order complementary filter (pure).

The barometric height ``z_k = h(p_k) - h_home`` (:func:`baro_height_m`: the ISA inverse of
:mod:`autopilot.atmosphere` minus the home ground's altitude, ``HOME_ALT_MM``) is fused
with the vertical acceleration the thrust model predicts,

    a_k = T_k cos(tilt_k) / m - g        (up positive; T the allocated collective thrust)

in the third-order complementary filter of baro-inertial height estimation (the filter of
ArduPilot's ``AP_InertialNav``, with the model acceleration in place of an accelerometer),
with state ``(h, v, b)`` -- height, climb rate (both up positive) and the bias ``b`` of the
model acceleration (the hover-thrust error, the motor lag, a force disturbance)::

    h  += v dt,  v += (a + b) dt               (prediction, every step)
    e   = z_k - h                              (innovation, on a new baro sample)
    h  += k1 e dt_b                            (E1)
    v  += k2 e dt_b                            (E2)
    b  += k3 e dt_b                            (E3)
    k1 = 3 / tau,  k2 = 3 / tau^2,  k3 = 1 / tau^3

(``dt`` the control period, ``dt_b`` the time since the previous baro sample), so the error
dynamics have a triple pole at ``-1 / tau``: the baro is trusted at
frequencies below ``1 / tau``, the model above it, and a constant model error is learnt by
``b`` (no steady-state climb error).  Without a baro sample in a step only the prediction
runs.  The model acceleration is used only while armed (a disarmed vehicle is held by
hand in SITL, or falls: the model cannot tell); disarmed, ``a`` is 0 and ``b`` is the
vertical acceleration itself (a baro-only filter with the same triple pole).  Near the
ground (:data:`GROUND_MARGIN_M`) only the model's upward acceleration is used.

:data:`TAU_S` = 0.5 s: with PX4 SITL's baro noise (a few Pa, about 0.3 m 1-sigma) at the
76 Hz control rate, the climb estimate's noise stays below about 0.1 m/s, while the lag
of the height estimate behind a 1 m/s climb stays near a centimetre (the model carries
the fast part).  The estimate is valid from the first sample (which initialises ``h``)
until :data:`BARO_TIMEOUT_US` passes without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.atmosphere import altitude_m
from mavlink_dialect.constants import HOME_ALT_MM

TAU_S = 0.5
"""Time constant (s) of the filter's triple pole."""
BARO_TIMEOUT_US = 1_000_000
"""Without a baro sample for this long (us), or for three of its sample intervals if that is
longer (a 1 Hz baro), the estimate is invalid (PX4's EKF2 drops a height source after a
similar outage); one sample makes it valid again."""
GROUND_MARGIN_M = 0.5
"""Within this of the home ground (height 0: SITL's flat ground is at the home altitude)
the model's downward acceleration is not used: resting on the ground, the ground's reaction
holds what the thrust model alone would have falling (:func:`model_accel_up_m_s2` sees the
thrust, not the ground), and the climb estimate would drift below zero."""
HOME_ALT_M = HOME_ALT_MM / 1000.0
MAX_INNOVATION_M = 50.0
"""A baro height further than this from the estimate (a reset, a new simulator) restarts
the filter at the measurement instead of slewing through it."""


PRESSURE_RANGE_HPA = (226.0, 1100.0)
"""The pressures read as a height: the ISA troposphere (11 km, 226.3 hPa) down to below the
Dead Sea shore (1100 hPa); outside it (or not a number) a HIL_SENSOR pressure is ignored."""


def baro_height_m(abs_pressure_hpa: float) -> float | None:
    """Height above the home ground (m) of a HIL_SENSOR ``abs_pressure`` (hPa); None if bad."""
    lo, hi = PRESSURE_RANGE_HPA
    if not (math.isfinite(abs_pressure_hpa) and lo <= abs_pressure_hpa <= hi):
        return None
    h = altitude_m(abs_pressure_hpa * 100.0) - HOME_ALT_M
    return h if math.isfinite(h) else None


@dataclass(frozen=True, slots=True)
class HeightEstimate:
    """The filter's state; ``last_baro_us`` None before the first sample."""

    height_m: float = 0.0
    climb_m_s: float = 0.0
    bias_m_s2: float = 0.0
    last_baro_us: int | None = None
    tau_s: float = TAU_S
    interval_us: int = 0
    """The time between the last two baro samples (their own times when given)."""
    last_sample_us: int | None = None
    """The last sample's own time (HIL_SENSOR ``time_usec``), when given."""

    def valid(self, now_us: int) -> bool:
        """True when a baro sample arrived within the timeout of ``now_us``."""
        last = self.last_baro_us
        return last is not None and \
            0 <= now_us - last <= max(BARO_TIMEOUT_US, 3 * self.interval_us)

    def update(self, dt_s: float, accel_up_m_s2: float | None, baro_height: float | None,
               now_us: int, sample_us: int | None = None) -> HeightEstimate:
        """One step of (E1)-(E3): predict over ``dt_s``; correct when ``baro_height`` is given.

        ``dt_b`` is the time between this baro sample and the previous one: their own times
        (``sample_us``, simulated time: a burst of samples after a stall of the process
        still counts as the time they cover), else the autopilot times of their arrival, in
        whole control periods ``dt_s`` (the samples are on the control grid); at most
        ``tau / 3`` (so ``k1`` never overshoots the measurement).  ``accel_up_m_s2``
        None (disarmed, or no model) predicts with no model acceleration.
        """
        last = self.last_baro_us
        if baro_height is not None and (last is None
                                        or abs(baro_height - self.height_m) > MAX_INNOVATION_M):
            return HeightEstimate(baro_height, 0.0, 0.0, now_us, self.tau_s,
                                  last_sample_us=sample_us)
        if last is None:
            return self
        tau = self.tau_s
        model = accel_up_m_s2 is not None and math.isfinite(accel_up_m_s2)
        a = accel_up_m_s2 if model and accel_up_m_s2 is not None else 0.0
        b = self.bias_m_s2
        h = self.height_m + self.climb_m_s * dt_s
        v = self.climb_m_s + (a + b) * dt_s
        if baro_height is None:
            return HeightEstimate(h, v, b, last, tau, self.interval_us, self.last_sample_us)
        prev = self.last_sample_us
        own = sample_us is not None and prev is not None and sample_us > prev
        interval = sample_us - prev if own and sample_us is not None and prev is not None \
            else now_us - last
        # Whole control periods: sample times are round(k T) us, so a raw difference is
        # 13157 or 13158 us by k, and two flights released at other k would differ.
        periods = round(interval * 1e-6 / dt_s) if dt_s > 0 else 0
        w = min(periods * dt_s, tau / 3.0) if periods > 0 else dt_s
        e = baro_height - h
        h, v, b = h + 3.0 / tau * e * w, v + 3.0 / tau**2 * e * w, b + e / tau**3 * w
        return HeightEstimate(h, v, b, now_us, tau, interval, sample_us)  # every field, in order


def model_accel_up_m_s2(thrust_n: float, cos_tilt: float, mass_kg: float,
                        gravity_m_s2: float) -> float:
    """Vertical acceleration (m/s^2, up) of the thrust model: ``T cos(tilt) / m - g``."""
    return thrust_n * cos_tilt / mass_kg - gravity_m_s2
