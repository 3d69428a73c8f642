"""One control step of the autopilot: law, then allocation to the four rotors.

This is the pure part of the 76 Hz loop, shared by the in-process simulation
(``sitl simulate``) and the autopilot process, so both fly the same arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from airframe.mixer import Allocation, QuadrotorGeometry
from autopilot import quaternion as quat
from autopilot.law import AttitudeLaw, LawOutput


class ControlOutput(NamedTuple):
    """What one step commands: the law's output, the allocation and the motor commands."""

    law: LawOutput
    allocation: Allocation
    motor_commands: tuple[float, float, float, float]


class AttitudeController:
    """The law of Proposition 1 (44) closed through the mixer of eq. (42)."""

    def __init__(self, law: AttitudeLaw, geometry: QuadrotorGeometry) -> None:
        self.law = law
        self.geometry = geometry

    def step(
        self,
        q: Sequence[float],
        omega_rad_s: Sequence[float],
        q_d: Sequence[float] = quat.IDENTITY,
        thrust_n: float = 0.0,
    ) -> ControlOutput:
        """Torque from the AHRS sample and the reference, then rotor commands for it."""
        out = self.law.torque(q, omega_rad_s, q_d)
        alloc = self.geometry.allocate(out.gamma_nm, thrust_n)
        return ControlOutput(out, alloc, self.geometry.commands_from_speeds_sq(alloc.speeds_sq))
