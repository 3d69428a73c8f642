"""The simulator's side of ``MAV_CMD_BA_SIM_SETUP`` (61002): the options a reset brings in.

Params 1-2 the noise seed (low and high 24 bits,
:func:`mavlink_dialect.constants.seed_params`), 3 noise on (1) or off (0), 4 the test stand
(1: translation locked, quadrotor only), 5-7 the rate-gyro range per axis (deg/s; 0: the
vehicle's own).  NaN keeps what is in force.  Checked by
:func:`mavlink_dialect.constants.sim_setup_reason` (the autopilot's check too) and here for
the model: a test stand on the rigid body is refused.

A setup is stored (:attr:`sitl.sim_core.SimCore.pending_setup`) and changes nothing until
the next ``MAV_CMD_BA_SIM_RESET``; that reset rebuilds the plant, the barometer and the
failures from the new options (:meth:`SimSetup.config`), so the flight that follows is,
sample for sample, the flight of a simulator started with ``sitl serve --seed S
[--no-noise] [--test-stand] [--rate-range-deg-s X,Y,Z]`` (shifted in time).  The reset's
body rates are checked against :data:`~mavlink_dialect.constants.SIM_RESET_MAX_RATE_DEG_S`
(a rate beyond the gyro's range is what Corollary 2's scenarios start from).  Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from mavlink_dialect.constants import SIM_SETUP_SEED_BITS, seed_of, sim_setup_reason
from sitl.plant import Model

if TYPE_CHECKING:
    from sitl.sim_core import ServeConfig

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class SimSetup:
    """The options a setup can change: seed, noise, test stand, rate-gyro range (deg/s)."""

    seed: int
    noise: bool
    test_stand: bool
    rate_range_deg_s: Vec3 | None
    """None: the vehicle's own range on every axis."""

    @classmethod
    def of(cls, config: ServeConfig) -> SimSetup:
        """The options in force in ``config``."""
        return cls(config.seed, config.noise, config.test_stand, config.rate_range_deg_s)

    def config(self, config: ServeConfig) -> ServeConfig:
        """``config`` with these options."""
        return replace(config, seed=self.seed, noise=self.noise, test_stand=self.test_stand,
                       rate_range_deg_s=self.rate_range_deg_s)

    def describe(self) -> str:
        """One line for the STATUSTEXT: ``seed 7, noise on, test stand off, rate range ...``."""
        rates = "the vehicle's" if self.rate_range_deg_s is None else \
            " ".join(f"{r:g}" for r in self.rate_range_deg_s) + " deg/s"
        return (f"seed {self.seed}, noise {'on' if self.noise else 'off'}, test stand "
                f"{'on' if self.test_stand else 'off'}, rate range {rates}")


def setup_request(params: Sequence[float], current: SimSetup, model: Model,
                  vehicle_rate_range_deg_s: Vec3) -> SimSetup | str:
    """The options the 7 params ask for (NaN: ``current``'s), or why not.

    ``vehicle_rate_range_deg_s`` is the airframe's own range: an axis set to 0 takes it
    (all three the airframe's: None, as ``sitl serve`` without ``--rate-range-deg-s``).
    """
    values = tuple(float(v) for v in params)
    why = sim_setup_reason(values)
    if why is not None:
        return why
    low, high, noise, stand, *rates = values
    keep_low, keep_high = math.isnan(low), math.isnan(high)
    bits = SIM_SETUP_SEED_BITS  # a seed kept whole (a serve --seed of 2**48 or more too)
    seed = seed_of(current.seed & ((1 << bits) - 1) if keep_low else low,
                   current.seed >> bits if keep_high else high)
    test_stand = current.test_stand if math.isnan(stand) else stand == 1.0
    if test_stand and model is not Model.QUADROTOR:
        return "param4 (test stand) locks the quadrotor's translation; the rigid body has none"
    old = current.rate_range_deg_s or vehicle_rate_range_deg_s
    new = [o if math.isnan(v) else (own if v == 0.0 else v)
           for v, o, own in zip(rates, old, vehicle_rate_range_deg_s, strict=True)]
    rate_range = None if tuple(new) == tuple(vehicle_rate_range_deg_s) \
        else (new[0], new[1], new[2])
    return SimSetup(seed, current.noise if math.isnan(noise) else noise == 1.0, test_stand,
                    rate_range)
