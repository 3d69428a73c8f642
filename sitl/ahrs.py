"""AHRS model: the 3DM-G of section 5, attitude quaternion and body rates at 76 Hz.

For each sample, from the true attitude ``q`` and body rates ``omega``:

1. attitude noise: ``q_m = q (x) exp(delta / 2)`` with ``delta ~ N(0, sigma_att^2 I3)`` a
   small rotation vector in body axes, renormalised;
2. rates: ``omega_m = sat_range(omega + bias + n)`` with ``n ~ N(0, sigma_rate^2 I3)``, the
   rate gyro saturating at its range ``|omega_bar_i|`` (Corollary 2);
3. latency: the controller receives the sample taken ``latency_samples`` periods earlier;
4. float32: each value rounded to single precision, as MAVLink carries it.

Noise comes from a seeded :class:`numpy.random.Generator`: the same seed gives the same
samples.  No clock: the caller decides when a sample is taken.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

from airframe.vehicle import AhrsParams

if TYPE_CHECKING:  # the generator is the caller's: importing this module needs no numpy
    import numpy as np

_FLOAT32X7 = struct.Struct("7f")
_BLOCK = 1024


class AhrsSample(NamedTuple):
    """One AHRS output: unit quaternion (body FRD to NED) and body rates (rad/s)."""

    q: tuple[float, float, float, float]
    omega_rad_s: tuple[float, float, float]


class Ahrs:
    """Sampled AHRS with noise, bias, gyro saturation, latency and float32 output."""

    def __init__(self, params: AhrsParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._att_sigma = math.radians(params.attitude_noise_deg)
        self._rate_sigma = math.radians(params.rate_noise_deg_s)
        self._bias = tuple(math.radians(b) for b in params.rate_bias_deg_s)
        self._range = tuple(math.radians(r) for r in params.rate_range_deg_s)
        self._noisy = self._att_sigma > 0.0 or self._rate_sigma > 0.0
        self._noise: list[list[float]] = []
        self._queue: deque[AhrsSample] = deque()

    def _next_noise(self) -> list[float]:
        if not self._noise:
            block = self._rng.standard_normal((_BLOCK, 6))
            block[:, :3] *= self._att_sigma
            block[:, 3:] *= self._rate_sigma
            self._noise = block.tolist()
            self._noise.reverse()
        return self._noise.pop()

    def measure(self, q: Sequence[float], omega_rad_s: Sequence[float]) -> AhrsSample:
        """The sample taken now from the true state (before latency)."""
        q0, q1, q2, q3 = q
        w1, w2, w3 = omega_rad_s
        b1, b2, b3 = self._bias
        if self._noisy:
            d1, d2, d3, n1, n2, n3 = self._next_noise()
            angle = math.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
            if angle > 0.0:
                s = math.sin(0.5 * angle) / angle
                p0, p1, p2, p3 = math.cos(0.5 * angle), d1 * s, d2 * s, d3 * s
                q0, q1, q2, q3 = (
                    q0 * p0 - q1 * p1 - q2 * p2 - q3 * p3,
                    q0 * p1 + q1 * p0 + q2 * p3 - q3 * p2,
                    q0 * p2 - q1 * p3 + q2 * p0 + q3 * p1,
                    q0 * p3 + q1 * p2 - q2 * p1 + q3 * p0,
                )
            w1, w2, w3 = w1 + n1, w2 + n2, w3 + n3
        inv = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        r1, r2, r3 = self._range
        w1, w2, w3 = w1 + b1, w2 + b2, w3 + b3
        values = (
            q0 * inv, q1 * inv, q2 * inv, q3 * inv,
            min(max(w1, -r1), r1), min(max(w2, -r2), r2), min(max(w3, -r3), r3),
        )
        if self.params.float32:  # rounded to float32 and back (as array("f") would)
            values = _FLOAT32X7.unpack(_FLOAT32X7.pack(*values))
        return AhrsSample(values[0:4], values[4:7])  # type: ignore[arg-type]

    def sample(self, q: Sequence[float], omega_rad_s: Sequence[float]) -> AhrsSample:
        """Take a sample now and return the one the controller sees (after latency)."""
        self._queue.append(self.measure(q, omega_rad_s))
        if len(self._queue) > self.params.latency_samples + 1:
            self._queue.popleft()
        return self._queue[0]
