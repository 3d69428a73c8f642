"""The simulated vehicle as a plant: its state, its AHRS, and one control period at a time.

:class:`Plant` is what both the in-process loop (:func:`sitl.simulation.simulate`) and the
simulator process (``sitl serve``) advance: sample the AHRS at ``t_k = k T``, take the
actuator command, integrate ``[t_k, t_k + T)`` in ``physics_substeps`` RK4 steps with the
command and the disturbance active at ``t_k`` held.  No clock and no I/O: the caller
decides when to advance.

Test stand (``locked_translation``, quadrotor only): the airframe turns freely about its
centre of mass, as on an attitude test rig: after each period the position and velocity
are put back to the start (or reset) values, so the attitude, the rates and the rotors
evolve as in free flight (their equations do not depend on position or velocity) and the
ground is never met.  :meth:`Plant.reset` puts the vehicle in a new initial state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import StrEnum

from airframe.vehicle import AhrsParams, Vehicle
from autopilot import quaternion as quat
from sitl.ahrs import Ahrs, AhrsSample
from sitl.disturbance import ZERO3, Disturbance, resultant
from sitl.ground import AIRBORNE, Contact, ContactEvent, Ground, contact, rest_pose
from sitl.integrator import renormalise_quaternion, unrolled_rk4
from sitl.quadrotor import Quadrotor
from sitl.rigid_body import RigidBody

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


class Model(StrEnum):
    """Which dynamics close the loop."""

    RIGID_BODY = "rigid-body"  # eqs. (5)-(6), the law's torque applied exactly
    QUADROTOR = "quadrotor"  # eqs. (32)-(42) with mixer, rotor limits and motor lag


class Plant:
    """One simulated vehicle (quadrotor or rigid body) with its AHRS.

    ``state`` holds the model's components (see :class:`~sitl.quadrotor.Quadrotor` and
    :class:`~sitl.rigid_body.RigidBody`); ``k`` counts control periods and
    ``t_s = k * period_s`` is the simulated time.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        model: Model = Model.QUADROTOR,
        init_euler_deg: Sequence[float] = (0.0, 0.0, 0.0),
        init_rates_deg_s: Sequence[float] = (0.0, 0.0, 0.0),
        altitude_m: float = 10.0,
        ahrs: AhrsParams | None = None,
        seed: int = 0,
        noise: bool = True,
        locked_translation: bool = False,
    ) -> None:
        self.vehicle = vehicle
        self.model = model
        params = ahrs if ahrs is not None else vehicle.ahrs
        self.ahrs_params = params if noise else params.without_noise()
        self.seed = seed
        import numpy as np  # the noise generator; importing this module needs no numpy

        self.ahrs = Ahrs(self.ahrs_params, np.random.default_rng(seed))
        self.period_s = vehicle.control_period_s
        self._h = self.period_s / vehicle.physics_substeps
        self._substeps = range(vehicle.physics_substeps)
        self.k = 0
        self.ground: Ground = AIRBORNE
        q0 = quat.from_euler_deg(init_euler_deg)
        w0 = [math.radians(w) for w in init_rates_deg_s]
        self.quadrotor = model is Model.QUADROTOR
        self.locked_translation = locked_translation and self.quadrotor
        self.fixed_position_m: Vec3 = (0.0, 0.0, -altitude_m)
        """The start (or reset) position (m, NED): where the test stand and the rigid body stay."""
        if self.quadrotor:
            self._dyn = Quadrotor(vehicle)
            self._hover = vehicle.geometry.hover_speed_rad_s(vehicle.hover_thrust_n)
            self.state: list[float] = [0.0, 0.0, -altitude_m, 0.0, 0.0, 0.0, *q0, *w0,
                                       *(self._hover,) * 4]
            self._q, self._w, self._q_start = Quadrotor.Q, Quadrotor.OMEGA, Quadrotor.Q_START
        else:
            self._body = RigidBody(vehicle.inertia_kg_m2)
            self.state = [*q0, *w0]
            self._q, self._w, self._q_start = RigidBody.Q, RigidBody.OMEGA, 0

    def reset(self, euler_deg: Sequence[float], rates_deg_s: Sequence[float],
              altitude_m: float) -> None:
        """A new initial state at the current time: position ``(0, 0, -altitude_m)``, at rest.

        Attitude and body rates as given, velocity 0, rotors at hover speed; the ground
        contact is recomputed: at ``altitude_m = 0`` (free quadrotor) the vehicle rests on
        the ground in its rest pose (level, heading kept), else it is in the air.
        """
        q0 = quat.from_euler_deg(euler_deg)
        w0 = [math.radians(w) for w in rates_deg_s]
        self.fixed_position_m = (0.0, 0.0, -altitude_m)
        self.ground = AIRBORNE
        if not self.quadrotor:
            self.state = [*q0, *w0]
            return
        self.state = [0.0, 0.0, -altitude_m, 0.0, 0.0, 0.0, *q0, *w0, *(self._hover,) * 4]
        if altitude_m <= 0.0 and not self.locked_translation:
            rest = rest_pose(self.state)
            self.state = [*rest, *self.state[Quadrotor.ROTORS]]
            self.ground = Ground(rest)

    @property
    def t_s(self) -> float:
        """Simulated time (s) of the current sample."""
        return self.k * self.period_s

    @property
    def t_us(self) -> int:
        """Simulated time in whole microseconds (as MAVLink's ``time_usec``)."""
        return round(self.k * self.period_s * 1e6)

    @property
    def q(self) -> list[float]:
        """True attitude quaternion (body FRD to NED)."""
        return self.state[self._q]

    @property
    def omega_rad_s(self) -> list[float]:
        """True body rates (rad/s)."""
        return self.state[self._w]

    @property
    def position_m(self) -> Vec3:
        """NED position (m); zero for the rigid body."""
        if not self.quadrotor:
            return ZERO3
        x, y, z = self.state[Quadrotor.POS]
        return (x, y, z)

    @property
    def velocity_m_s(self) -> Vec3:
        """NED velocity (m/s); zero for the rigid body."""
        if not self.quadrotor:
            return ZERO3
        x, y, z = self.state[Quadrotor.VEL]
        return (x, y, z)

    @property
    def rotor_speeds_rad_s(self) -> Vec4:
        """Rotor speeds (rad/s); zero for the rigid body."""
        if not self.quadrotor:
            return (0.0, 0.0, 0.0, 0.0)
        a, b, c, d = self.state[Quadrotor.ROTORS]
        return (a, b, c, d)

    def rotor_wrench(self) -> Vec4:
        """``(Gamma1, Gamma2, Gamma3, T)`` of the rotors now (N m, N)."""
        if not self.quadrotor:
            return (0.0, 0.0, 0.0, 0.0)
        return self._dyn.rotor_wrench(self.state)

    def apply_ground(self) -> Contact | None:
        """The ground contact of :mod:`sitl.ground` after a period (quadrotor only).

        In the air it leaves the state as it is, so an airborne flight is not changed.
        """
        if not self.quadrotor:
            return None
        if self.locked_translation:  # the test stand never meets the ground
            return Contact(self.state, self.ground, ContactEvent.NONE, 0.0)
        if self.ground.rest is None and not self.state[2] > 0.0:  # contact()'s airborne case
            return Contact(self.state, self.ground, ContactEvent.NONE, 0.0)  # (no thrust needed)
        c = contact(self.state, self.ground, thrust_n=self.rotor_wrench()[3],
                    weight_n=self.vehicle.hover_thrust_n)
        self.state, self.ground = c.state, c.ground
        return c

    def restart_ahrs(self) -> None:
        """Start the AHRS noise sequence again from the seed (and empty its latency)."""
        import numpy as np

        self.ahrs = Ahrs(self.ahrs_params, np.random.default_rng(self.seed))

    def sample(self) -> AhrsSample:
        """The AHRS sample the controller receives at the current time."""
        return self.ahrs.sample(self.q, self.omega_rad_s)

    def disturbance(self, disturbances: Sequence[Disturbance]) -> tuple[Vec3, Vec3]:
        """Body torque and NED force of the disturbances active now."""
        if not disturbances:
            return ZERO3, ZERO3
        return resultant(disturbances, self.t_s, self.q)

    def advance(
        self,
        command: Sequence[float],
        torque_ext_nm: Vec3 = ZERO3,
        force_ext_n: Vec3 = ZERO3,
    ) -> None:
        """Integrate one control period and step ``k``.

        ``command`` is the rotor speed command (rad/s, 4 values) for the quadrotor, the
        body torque (N m, 3 values) for the rigid body.
        """
        y = self.state
        h, q_start = self._h, self._q_start
        rk4 = unrolled_rk4(len(y))  # rk4_step written out: the same results
        if self.quadrotor:
            f = self._dyn.derivative
            for _ in self._substeps:
                y = renormalise_quaternion(
                    rk4(f, y, h, command, torque_ext_nm, force_ext_n), q_start)
            if self.locked_translation:
                y = [*self.fixed_position_m, 0.0, 0.0, 0.0, *y[Quadrotor.Q_START:]]
        else:
            g1, g2, g3 = command
            torque = (g1 + torque_ext_nm[0], g2 + torque_ext_nm[1], g3 + torque_ext_nm[2])
            f = self._body.derivative
            for _ in self._substeps:
                y = renormalise_quaternion(rk4(f, y, h, torque), q_start)
        self.state = y
        self.k += 1
