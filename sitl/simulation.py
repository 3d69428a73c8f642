"""The closed loop in one process: AHRS sample, law, mixer, dynamics, at the AHRS rate.

Each control period ``T = 1 / rate_hz`` (1/76 s): the AHRS samples the true state at
``t_k = k T``, the controller (:class:`autopilot.controller.AttitudeController`, or the law
alone on the rigid body) computes its command, and the dynamics are integrated over
``[t_k, t_k + T)`` in ``physics_substeps`` RK4 steps with that command and the
disturbances active at ``t_k`` held.  Time is the simulated clock alone; wall time is only
measured for the real-time factor.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from autopilot import quaternion as quat
from autopilot.controller import AttitudeController
from autopilot.law import AttitudeLaw
from sitl.ahrs import Ahrs
from sitl.disturbance import ZERO3, resultant
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.quadrotor import Quadrotor
from sitl.rigid_body import RigidBody
from sitl.scenarios import Scenario
from sitl.vehicle import Vehicle

Array = NDArray[np.float64]


class Model(StrEnum):
    """Which dynamics close the loop."""

    RIGID_BODY = "rigid-body"  # eqs. (5)-(6), the law's torque applied exactly
    QUADROTOR = "quadrotor"  # eqs. (32)-(42) with mixer, rotor limits and motor lag


@dataclass(slots=True)
class Trajectory:
    """Samples of one closed-loop run, one row per control period (SI units, body axes).

    ``q``/``omega_rad_s`` are the true state, ``q_meas``/``omega_meas_rad_s`` what the AHRS
    gave the controller, ``demand_nm`` the law before saturation, ``gamma_nm`` the law's
    command, ``applied_nm`` the torque the actuators produced at the sample time and
    ``disturbance_nm`` the external body torque.
    """

    scenario: Scenario
    model: Model
    law: AttitudeLaw
    vehicle: Vehicle
    seed: int
    noise: bool
    t_s: Array
    q: Array
    omega_rad_s: Array
    q_ref: Array
    q_meas: Array
    omega_meas_rad_s: Array
    demand_nm: Array
    gamma_nm: Array
    applied_nm: Array
    disturbance_nm: Array
    fault: NDArray[np.bool_]
    motor_commands: Array
    rotor_speeds_rad_s: Array
    position_m: Array
    wall_time_s: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def sim_time_s(self) -> float:
        """Simulated time covered (s)."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0


def initial_attitude(scenario: Scenario) -> quat.Quat:
    """Initial quaternion of a scenario from its ZYX Euler angles."""
    r, p, y = (math.radians(a) for a in scenario.init_euler_deg)
    q = quat.from_euler_zyx(r, p, y)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def simulate(
    scenario: Scenario,
    law: AttitudeLaw,
    vehicle: Vehicle,
    *,
    model: Model = Model.QUADROTOR,
    seed: int = 0,
    noise: bool = True,
    altitude_m: float = 10.0,
) -> Trajectory:
    """Fly ``scenario`` in process and return the sampled trajectory."""
    ahrs_params = vehicle.ahrs if noise else vehicle.ahrs.without_noise()
    if scenario.rate_range_deg_s is not None:
        from dataclasses import replace

        ahrs_params = replace(ahrs_params, rate_range_deg_s=scenario.rate_range_deg_s)
    ahrs = Ahrs(ahrs_params, np.random.default_rng(seed))
    period = vehicle.control_period_s
    steps = max(1, round(scenario.duration_s / period))
    h = period / vehicle.physics_substeps
    substeps = range(vehicle.physics_substeps)
    geometry = vehicle.geometry
    controller = AttitudeController(law, geometry)
    thrust_n = vehicle.hover_thrust_n
    q_init = initial_attitude(scenario)
    w_init = tuple(math.radians(w) for w in scenario.init_rates_deg_s)
    reference = scenario.reference
    constant_ref = reference.is_identity
    disturbances = scenario.disturbances

    quad = model is Model.QUADROTOR
    if quad:
        dyn = Quadrotor(vehicle)
        s_hover = geometry.hover_speed_rad_s(thrust_n)
        y: list[float] = [0.0, 0.0, -altitude_m, 0.0, 0.0, 0.0, *q_init, *w_init, *([s_hover] * 4)]
        qs, ws = Quadrotor.Q, Quadrotor.OMEGA
        q_start = Quadrotor.Q_START
    else:
        body = RigidBody(vehicle.inertia_kg_m2)
        y = [*q_init, *w_init]
        qs, ws = RigidBody.Q, RigidBody.OMEGA
        q_start = 0

    rows: list[tuple] = []
    append = rows.append
    zero4 = (0.0, 0.0, 0.0, 0.0)
    wall0 = time.perf_counter()
    for k in range(steps + 1):
        t = k * period
        q_true = y[qs]
        w_true = y[ws]
        sample = ahrs.sample(q_true, w_true)
        q_d = quat.IDENTITY if constant_ref else reference.quaternion(t)
        if disturbances:
            dist_torque, dist_force = resultant(disturbances, t, q_true)
        else:
            dist_torque, dist_force = ZERO3, ZERO3
        if quad:
            out = controller.step(sample.q, sample.omega_rad_s, q_d, thrust_n)
            law_out = out.law
            commands = out.motor_commands
            speed_cmd = geometry.speeds_from_commands(commands)
            rotors = y[Quadrotor.ROTORS]
            applied = dyn.rotor_wrench(y)[0:3]
            pos = y[Quadrotor.POS]
        else:
            law_out = law.torque(sample.q, sample.omega_rad_s, q_d)
            commands = rotors = zero4
            applied = law_out.gamma_nm
            pos = ZERO3
        append((t, *q_true, *w_true, *q_d, *sample.q, *sample.omega_rad_s, *law_out.demand_nm,
                *law_out.gamma_nm, *applied, *dist_torque, law_out.fault, *commands, *rotors,
                *pos))
        if k == steps:
            break
        if quad:
            for _ in substeps:
                y = renormalise_quaternion(
                    rk4_step(dyn.derivative, y, h, speed_cmd, dist_torque, dist_force), q_start)
        else:
            g1, g2, g3 = law_out.gamma_nm
            torque = (g1 + dist_torque[0], g2 + dist_torque[1], g3 + dist_torque[2])
            for _ in substeps:
                y = renormalise_quaternion(rk4_step(body.derivative, y, h, torque), q_start)
    wall = time.perf_counter() - wall0

    data = np.array(rows, dtype=float)
    cols = np.cumsum([0, 1, 4, 3, 4, 4, 3, 3, 3, 3, 3, 1, 4, 4, 3])
    part = [data[:, a:b] for a, b in zip(cols[:-1], cols[1:], strict=True)]
    return Trajectory(
        scenario=scenario, model=model, law=law, vehicle=vehicle, seed=seed, noise=noise,
        t_s=part[0][:, 0], q=part[1], omega_rad_s=part[2], q_ref=part[3], q_meas=part[4],
        omega_meas_rad_s=part[5], demand_nm=part[6], gamma_nm=part[7], applied_nm=part[8],
        disturbance_nm=part[9], fault=part[10][:, 0].astype(bool), motor_commands=part[11],
        rotor_speeds_rad_s=part[12], position_m=part[13], wall_time_s=wall,
    )
