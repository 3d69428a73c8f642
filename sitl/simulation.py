"""The closed loop in one process: AHRS sample, law, mixer, dynamics, at the AHRS rate.

Each control period ``T = 1 / rate_hz`` (1/76 s): the AHRS samples the true state at
``t_k = k T``, the controller (:class:`autopilot.controller.AttitudeController`, or the law
alone on the rigid body) computes its command, and the :class:`~sitl.plant.Plant` is
advanced over ``[t_k, t_k + T)`` with that command and the disturbances active at ``t_k``.
Time is the simulated clock alone; wall time is only measured for the real-time factor.

Collective thrust (quadrotor): the reference's ``thrust(t)`` (0..1) of the rotors' full
thrust, ``None`` the paper's hover thrust ``T = m g``, as the autopilot scales an offboard
thrust (``MPC_THR_HOVER`` is ``m g`` over the full thrust).  While ``hold_height(t)`` the
vertical controller of the autopilot (:func:`autopilot.vertical.vertical_step`, PX4's
defaults of :mod:`autopilot.param_table`) holds the height the vehicle had when the hold
began; in process it reads the TRUE height and climb rate (the autopilot process reads its
barometric estimate, :mod:`autopilot.altitude`: the heights differ by the barometer's noise,
about 0.3 m, which the attitude hardly sees) and the AHRS's attitude for its tilt
compensation.  ``scenario.test_stand`` locks the quadrotor's translation
(:class:`~sitl.plant.Plant` ``locked_translation``, as ``sitl serve --test-stand``).

Compiled kernel: the cases :func:`sitl.kernel_simulate.kernel_supported` accepts (a
:class:`~sitl.scenarios.Reference`, the bounded or unbounded law, no test stand) run the same
arithmetic compiled (:mod:`sitl.kernel_simulate`, numba, cached on disk), with the same
results, once its first use in the process pays (:func:`kernel_wanted`;
``BA_KERNEL_SIMULATE=1`` always, ``0`` never).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from airframe.vehicle import Vehicle
from autopilot import quaternion as quat
from autopilot.controller import AttitudeController
from autopilot.law import AttitudeLaw
from autopilot.vertical import VerticalConfig, VerticalState, cos_tilt, vertical_step
from sitl.plant import Model, Plant
from sitl.scenarios import Profile, Reference, Scenario

Array = NDArray[np.float64]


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


def simulate(
    scenario: Scenario,
    law: AttitudeLaw,
    vehicle: Vehicle,
    *,
    model: Model = Model.QUADROTOR,
    seed: int = 0,
    noise: bool = True,
    altitude_m: float | None = None,
) -> Trajectory:
    """Fly ``scenario`` in process and return the sampled trajectory.

    Raises ValueError for a test stand on the rigid body (it has no translation to lock).
    """
    if scenario.test_stand and model is not Model.QUADROTOR:
        raise ValueError("test_stand locks the quadrotor's translation; the rigid body has "
                         "none")
    ahrs = vehicle.ahrs
    if scenario.rate_range_deg_s is not None:
        ahrs = replace(ahrs, rate_range_deg_s=scenario.rate_range_deg_s)
    plant = Plant(vehicle, model=model, init_euler_deg=scenario.init_euler_deg,
                  init_rates_deg_s=scenario.init_rates_deg_s,
                  altitude_m=scenario.altitude_m if altitude_m is None else altitude_m,
                  ahrs=ahrs, seed=seed, noise=noise, locked_translation=scenario.test_stand)
    steps = max(1, round(scenario.duration_s / plant.period_s))
    geometry = vehicle.geometry
    controller = AttitudeController(law, geometry)
    reference = scenario.reference
    thrust_n = _thrust_n(vehicle, reference.thrust(0.0))
    thrust = _Thrust(vehicle, reference, plant)
    fixed_thrust = reference.constant_thrust and not reference.hold_height(0.0)
    constant_ref = reference.is_identity
    disturbances = scenario.disturbances
    quad = plant.quadrotor
    if kernel_wanted(steps):
        from sitl import kernel_simulate as kernel  # numba: imported where used

        if kernel.kernel_supported(scenario, law, model):
            data, wall = kernel.simulate_kernel(scenario, law, vehicle, plant, steps, thrust_n)
            return _trajectory(data, wall, scenario, law, vehicle, model, seed, noise)
    _PYTHON_STEPS[0] += steps

    rows: list[tuple] = []
    append = rows.append
    zero4 = (0.0, 0.0, 0.0, 0.0)
    wall0 = time.perf_counter()
    for k in range(steps + 1):
        t = plant.t_s
        q_true = plant.q
        sample = plant.sample()
        q_d = quat.IDENTITY if constant_ref else reference.quaternion(t)
        dist_torque, dist_force = plant.disturbance(disturbances)
        if quad:
            if not fixed_thrust:
                thrust_n = thrust.at(t, sample.q)
            out = controller.step(sample.q, sample.omega_rad_s, q_d, thrust_n)
            law_out = out.law
            commands = out.motor_commands
            command = geometry.speeds_from_commands(commands)
            rotors = plant.rotor_speeds_rad_s
            applied = plant.rotor_wrench()[0:3]
        else:
            law_out = law.torque(sample.q, sample.omega_rad_s, q_d)
            commands = rotors = zero4
            command = applied = law_out.gamma_nm
        append((t, *q_true, *plant.omega_rad_s, *q_d, *sample.q, *sample.omega_rad_s,
                *law_out.demand_nm, *law_out.gamma_nm, *applied, *dist_torque, law_out.fault,
                *commands, *rotors, *plant.position_m))
        if k == steps:
            break
        plant.advance(command, dist_torque, dist_force)
        plant.apply_ground()
    wall = time.perf_counter() - wall0
    return _trajectory(np.array(rows, dtype=float), wall, scenario, law, vehicle, model,
                       seed, noise)


#: Python-loop steps (about 1 s of it) after which the compiled kernel's first use in a
#: process, numba's import and its cache load (0.5-1 s), has paid for itself.
KERNEL_AFTER_STEPS = 30_000
_PYTHON_STEPS = [0]  # steps this process flew on the Python loop


def kernel_wanted(steps: int) -> bool:
    """Whether a run of ``steps`` periods goes to the compiled kernel (when it can fly it).

    ``BA_KERNEL_SIMULATE=1``: always, ``0``: never (the Python loop, for comparison);
    unset (or any other value): once it pays, i.e. when numba is already loaded in the
    process or this run and the earlier Python-loop runs reach :data:`KERNEL_AFTER_STEPS`.
    The results are the same either way (:mod:`sitl.kernel_simulate`).
    """
    mode = os.environ.get("BA_KERNEL_SIMULATE", "auto")
    if mode in ("0", "1"):
        return mode == "1"
    return "numba" in sys.modules or _PYTHON_STEPS[0] + steps >= KERNEL_AFTER_STEPS


def _trajectory(data: Array, wall: float, scenario: Scenario, law: AttitudeLaw,
                vehicle: Vehicle, model: Model, seed: int, noise: bool) -> Trajectory:
    """The :class:`Trajectory` of the rows ``data`` (one column per component, in order)."""
    cols = np.cumsum([0, 1, 4, 3, 4, 4, 3, 3, 3, 3, 3, 1, 4, 4, 3])
    part = [data[:, a:b] for a, b in zip(cols[:-1], cols[1:], strict=True)]
    return Trajectory(
        scenario=scenario, model=model, law=law, vehicle=vehicle, seed=seed, noise=noise,
        t_s=part[0][:, 0], q=part[1], omega_rad_s=part[2], q_ref=part[3], q_meas=part[4],
        omega_meas_rad_s=part[5], demand_nm=part[6], gamma_nm=part[7], applied_nm=part[8],
        disturbance_nm=part[9], fault=part[10][:, 0].astype(bool), motor_commands=part[11],
        rotor_speeds_rad_s=part[12], position_m=part[13], wall_time_s=wall,
    )


def _thrust_n(vehicle: Vehicle, thrust: float | None) -> float:
    """Collective thrust (N) of a normalised one (0..1); None: the hover thrust ``m g``."""
    return vehicle.hover_thrust_n if thrust is None \
        else thrust * vehicle.geometry.max_thrust_n


class _Thrust:
    """The collective thrust a profile asks for, with the vertical controller's memory."""

    def __init__(self, vehicle: Vehicle, reference: Reference | Profile, plant: Plant) -> None:
        self.vehicle = vehicle
        self.reference = reference
        self.plant = plant
        hover = min(1.0, vehicle.hover_thrust_n / vehicle.geometry.max_thrust_n)
        self.config = VerticalConfig(hover_thrust=hover, gravity_m_s2=vehicle.gravity_m_s2)
        self.state: VerticalState | None = None  # None: not holding

    def at(self, t_s: float, q_meas: tuple[float, float, float, float]) -> float:
        """Thrust (N) for the period starting at ``t_s`` (``q_meas``: the AHRS attitude)."""
        ref = self.reference
        if not ref.hold_height(t_s):
            self.state = None
            return _thrust_n(self.vehicle, ref.thrust(t_s))
        p = self.plant
        height, climb = -p.position_m[2], -p.velocity_m_s[2]
        if self.state is None:
            self.state = VerticalState.holding(height)
        self.state, out = vertical_step(self.state, self.config, climb_cmd_m_s=0.0,
                                        height_m=height, climb_m_s=climb,
                                        cos_tilt_=cos_tilt(q_meas), dt_s=p.period_s)
        return out.thrust * self.vehicle.geometry.max_thrust_n
