"""Ground contact of the simulated quadrotor: a flat, rigid, sticky plane at NED ``z = 0``.

The vehicle starts at ``z = -altitude`` (NED, z down).  The check runs after each control
period, on the state the integrator produced (state layout of :mod:`sitl.quadrotor`):

* airborne and ``z <= 0``: nothing happens; the state is returned as it is (the very same
  list), so the ground never changes a trajectory flown in the air;
* airborne and ``z > 0`` (below the plane): **touchdown**.  The impact is inelastic and
  without sliding: ``z = 0``, NED velocity ``v = 0``, body rates ``omega = 0``, and the
  vehicle sits on its legs: attitude level with its yaw kept,
  ``q = (cos(psi/2), 0, 0, sin(psi/2))`` with ``psi`` the ZYX yaw of the touching attitude
  (:func:`autopilot.quaternion.level_with_heading`).
  That pose is the *rest pose*; the impact speed reported is ``|v|`` (m/s) at detection;
* on the ground: while the rotors' thrust ``T <= m g`` (or the period's integration did not
  leave the plane, ``z > 0``) the vehicle stays: position, velocity, attitude and rates are
  reset to the rest pose, the rotor speeds keep what the motors did (they spin as commanded);
* on the ground with ``T > m g`` and the integrated ``z <= 0``: **lift-off**; the integrated
  state is kept and the vehicle flies again.

External forces do not lift the vehicle off by themselves (only ``T > m g`` does) and the
legs carry any torque while it rests: a simple contact for a simulator whose subject is
attitude control, not landing gear.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

from autopilot.quaternion import level_with_heading
from sitl.quadrotor import Quadrotor


class ContactEvent(StrEnum):
    """What happened at the plane during the last period."""

    NONE = "none"
    TOUCHDOWN = "touchdown"
    LIFTOFF = "lift-off"


@dataclass(frozen=True, slots=True)
class Ground:
    """Contact state: ``rest`` is the rest pose (state components 0..12) while on the ground."""

    rest: tuple[float, ...] | None = None

    @property
    def on_ground(self) -> bool:
        """True while the vehicle rests on the plane."""
        return self.rest is not None


AIRBORNE = Ground()


class Contact(NamedTuple):
    """Result of :func:`contact`: the state to continue from, the new contact state, the event.

    ``impact_speed_m_s`` is ``|v|`` at touchdown, else 0.
    """

    state: list[float]
    ground: Ground
    event: ContactEvent
    impact_speed_m_s: float


def rest_pose(state: Sequence[float]) -> tuple[float, ...]:
    """The pose the vehicle takes on touching down from ``state`` (components 0..12)."""
    x, y = state[0], state[1]
    return (x, y, 0.0, 0.0, 0.0, 0.0, *level_with_heading(state[Quadrotor.Q]), 0.0, 0.0, 0.0)


def contact(
    state: list[float], ground: Ground, *, thrust_n: float, weight_n: float
) -> Contact:
    """Apply the contact model of the module docstring after one period.

    ``state`` is the integrated quadrotor state, ``thrust_n`` the rotors' thrust ``T`` in it
    (N) and ``weight_n`` the weight ``m g`` (N).
    """
    z = state[2]
    if ground.rest is None:
        if not z > 0.0:
            return Contact(state, ground, ContactEvent.NONE, 0.0)
        vx, vy, vz = state[Quadrotor.VEL]
        rest = rest_pose(state)
        held = [*rest, *state[Quadrotor.ROTORS]]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return Contact(held, Ground(rest), ContactEvent.TOUCHDOWN, speed)
    if thrust_n > weight_n and z <= 0.0:
        return Contact(list(state), AIRBORNE, ContactEvent.LIFTOFF, 0.0)
    return Contact([*ground.rest, *state[Quadrotor.ROTORS]], ground, ContactEvent.NONE, 0.0)
