"""Batch closed loops: the compiled kernels against the numpy references and the scalar
law and models (1e-12), the batch allocation against the mixer, Shoemake's quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot.controller import AttitudeController
from autopilot.law import Gains
from sitl.batch import (
    CONVERGED,
    SETTLE,
    VIOLATIONS,
    LoopSpec,
    rigid_body_metrics,
    uniform_quaternions,
)
from sitl.batch_quadrotor import allocate_batch
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.kernels import AVAILABLE, BACKENDS, advance_states, run_metrics
from sitl.quadrotor import Quadrotor
from sitl.rigid_body import RigidBody

VEHICLE = load_vehicle()
PAPER = Gains.paper()
RHO = np.array(PAPER.rho_rad_s)
needs_numba = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")


def states(n: int, seed: int, rate_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return uniform_quaternions(n, rng), rng.uniform(-1.0, 1.0, (n, 3)) * RHO * rate_scale


def test_uniform_quaternions_are_unit_and_uniform() -> None:
    q = uniform_quaternions(200_000, np.random.default_rng(5))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # Uniform on S^3: every component has mean 0 and E[q_i^2] = 1/4; |q0| = cos(angle / 2)
    # with the rotation angle distributed as (1 - cos a) / pi, mean pi/2 + 2/pi.
    np.testing.assert_allclose(q.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose((q * q).mean(axis=0), 0.25, atol=0.005)
    angle = 2.0 * np.arccos(np.minimum(np.abs(q[:, 0]), 1.0))
    assert abs(angle.mean() - (math.pi / 2 + 2 / math.pi)) < 0.01


@pytest.mark.parametrize("thrust_n", [VEHICLE.hover_thrust_n, 0.0, 7.5, 40.0])
def test_allocate_batch_equals_the_mixer(thrust_n: float) -> None:
    geo = VEHICLE.geometry
    rng = np.random.default_rng(11)
    g = rng.uniform(-1.0, 1.0, (3000, 3)) * np.array([0.7, 0.7, 0.3])
    g[:200] *= 1e-3  # demands that fit
    g[200] = (math.nan, 0.0, 0.0)
    g[201] = (0.0, math.inf, 0.0)
    *sr, limited = allocate_batch(geo, g[:, 0], g[:, 1], g[:, 2], thrust_n)
    ref = [geo.allocate(tuple(row), thrust_n) for row in g]
    np.testing.assert_allclose(np.stack(sr, axis=1), [a.speeds_sq for a in ref], rtol=0,
                               atol=1e-12 * geo.max_speed_rad_s**2)
    np.testing.assert_array_equal(limited, [a.limited for a in ref])


@needs_numba
@pytest.mark.parametrize("law", ["bounded", "no-sign-selection", "unbounded"])
def test_compiled_rigid_body_step_equals_scalar_law_and_model(law: str) -> None:
    spec = LoopSpec.of(law, PAPER, VEHICLE, 1.0)
    q, w = states(64, 1, rate_scale=3.0)
    rows = np.hstack([q, w])
    got = advance_states(spec, False, rows)
    scalar_law = spec.law()
    body = RigidBody(VEHICLE.inertia_kg_m2)
    h = VEHICLE.control_period_s / VEHICLE.physics_substeps
    for row, out in zip(rows, got, strict=True):
        y = list(row)
        torque = scalar_law.torque(y[0:4], y[4:7]).gamma_nm
        for _ in range(VEHICLE.physics_substeps):
            y = renormalise_quaternion(rk4_step(body.derivative, y, h, torque), 0)
        np.testing.assert_allclose(out, y, rtol=0, atol=1e-12)


@needs_numba
def test_compiled_quadrotor_step_equals_controller_mixer_and_model() -> None:
    spec = LoopSpec.of("bounded", PAPER, VEHICLE, 1.0)
    q, w = states(64, 2, rate_scale=2.0)
    rng = np.random.default_rng(3)
    geo = VEHICLE.geometry
    hover = geo.hover_speed_rad_s(VEHICLE.hover_thrust_n)
    rows = np.hstack([rng.normal(size=(64, 6)), q, w, hover + rng.uniform(-60, 60, (64, 4))])
    got = advance_states(spec, True, rows)
    controller = AttitudeController(spec.law(), geo)
    quad = Quadrotor(VEHICLE)
    h = VEHICLE.control_period_s / VEHICLE.physics_substeps
    for row, out in zip(rows, got, strict=True):
        y = list(row)
        step = controller.step(y[6:10], y[10:13], thrust_n=VEHICLE.hover_thrust_n)
        command = geo.speeds_from_commands(step.motor_commands)
        for _ in range(VEHICLE.physics_substeps):
            y = renormalise_quaternion(
                rk4_step(quad.derivative, y, h, command, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 6)
        np.testing.assert_allclose(out, y, rtol=0, atol=1e-12)


@needs_numba
@pytest.mark.parametrize("quadrotor", [False, True])
@pytest.mark.parametrize("law", ["bounded", "no-sign-selection", "unbounded"])
def test_compiled_loop_equals_numpy_reference(quadrotor: bool, law: str) -> None:
    spec = LoopSpec.of(law, PAPER, VEHICLE, 2.0)
    q, w = states(48, 4, rate_scale=1.5)
    fast = run_metrics(spec, quadrotor, q, w, "numba")
    ref = run_metrics(spec, quadrotor, q, w, "numpy")
    assert np.array_equal(np.isinf(fast), np.isinf(ref))
    finite = np.isfinite(ref)
    np.testing.assert_allclose(fast[finite], ref[finite], rtol=0, atol=1e-9)


def test_numpy_reference_is_the_batch_of_scalar_runs() -> None:
    """Per-case figures of the numpy loop equal single rigid bodies flown one by one."""
    spec = LoopSpec.of("bounded", PAPER, VEHICLE, 4.0)
    q, w = states(6, 7)
    batch = rigid_body_metrics(spec, q, w)
    for i in range(6):
        one = rigid_body_metrics(spec, q[i:i + 1], w[i:i + 1])
        np.testing.assert_allclose(one[0], batch[i], rtol=0, atol=1e-12)


def test_law_variants_show_their_properties() -> None:
    """(26) never breaks its bounds; (31) does once the rates start beyond rho (Theorem 1's
    linear region is |omega_i| <= rho_i); (26) converges from every attitude."""
    q, w = states(64, 9, rate_scale=2.5)
    bounded = run_metrics(LoopSpec.of("bounded", PAPER, VEHICLE, 8.0), False, q, w,
                          BACKENDS[0])
    unbounded = run_metrics(LoopSpec.of("unbounded", PAPER, VEHICLE, 8.0), False, q, w,
                            BACKENDS[0])
    assert bounded[:, VIOLATIONS].sum() == 0
    assert unbounded[:, VIOLATIONS].sum() > 0
    assert bounded[:, CONVERGED].all()
    assert np.isfinite(bounded[:, SETTLE]).all()
