"""The compiled ``sitl simulate`` (sitl/kernel_simulate.py) flies what the Python loop flies."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot.law import BoundedLaw, Gains, UnboundedLaw
from sitl import kernel_simulate, simulation
from sitl.disturbance import Disturbance, Frame
from sitl.scenarios import SCENARIOS, Profile, Reference, Scenario, Segment
from sitl.simulation import Model, Trajectory, simulate

pytestmark = pytest.mark.skipif(not kernel_simulate.AVAILABLE, reason="numba not installed")

VEHICLE = load_vehicle()
LAW = BoundedLaw(Gains.paper())
ARRAYS = ("t_s", "q", "omega_rad_s", "q_ref", "q_meas", "omega_meas_rad_s", "demand_nm",
          "gamma_nm", "applied_nm", "disturbance_nm", "fault", "motor_commands",
          "rotor_speeds_rad_s", "position_m")
TOL = 1e-12


def both(monkeypatch: pytest.MonkeyPatch, *args: object,
         **kwargs: object) -> tuple[Trajectory, Trajectory]:
    """The Python loop's trajectory and the kernel's, for the same call."""
    monkeypatch.setenv("BA_KERNEL_SIMULATE", "0")
    python = simulate(*args, **kwargs)  # type: ignore[arg-type]
    monkeypatch.setenv("BA_KERNEL_SIMULATE", "1")
    kernel = simulate(*args, **kwargs)  # type: ignore[arg-type]
    return python, kernel


def assert_same(python: Trajectory, kernel: Trajectory) -> None:
    """Every Trajectory array agrees to :data:`TOL` (NaN where NaN)."""
    for name in ARRAYS:
        a = np.asarray(getattr(python, name), dtype=float)
        b = np.asarray(getattr(kernel, name), dtype=float)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(b, a, rtol=0.0, atol=TOL, equal_nan=True, err_msg=name)


@pytest.mark.parametrize("noise", [True, False])
@pytest.mark.parametrize("model", list(Model))
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_builtins_agree_with_the_python_loop(monkeypatch: pytest.MonkeyPatch, name: str,
                                             model: Model, noise: bool) -> None:
    scenario = SCENARIOS[name]
    assert kernel_simulate.kernel_supported(scenario, LAW, model)
    python, kernel = both(monkeypatch, scenario, LAW, VEHICLE, model=model, seed=5,
                          noise=noise)
    assert_same(python, kernel)
    assert np.ptp(kernel.q, axis=0).max() > 0.01  # it flew something


J_FULL = ((8.28e-3, 1.5e-3, -1.0e-3), (1.5e-3, 9.0e-3, 2.0e-3), (-1.0e-3, 2.0e-3, 15.7e-3))
ODD_VEHICLE = dataclasses.replace(VEHICLE, inertia_kg_m2=J_FULL, physics_substeps=3,
                                  ahrs=dataclasses.replace(
                                      VEHICLE.ahrs, latency_samples=2, float32=False,
                                      rate_bias_deg_s=(0.5, -0.3, 0.2)))
ODD_SCENARIO = Scenario(
    name="odd", description="every branch the kernel has", duration_s=6.0,
    init_euler_deg=(35.0, -20.0, 40.0), init_rates_deg_s=(20.0, -10.0, 30.0),
    reference=Reference(offset_deg=(5.0, 0.0, 10.0), amplitude_deg=(10.0, 5.0, 0.0),
                        period_s=2.0, start_s=1.0),
    disturbances=(
        Disturbance(1.0, 0.5, torque_nm=(0.02, 0.0, 0.1), force_n=(1.0, 0.0, 2.0),
                    frame=Frame.WORLD),
        Disturbance(2.0, 0.3, torque_nm=(0.0, 0.03, 0.0), force_n=(0.5, 0.5, 3.0),
                    frame=Frame.BODY),
        Disturbance(2.1, 0.1, torque_nm=(-0.01, 0.02, 0.0), frame=Frame.BODY),
    ),
    altitude_m=0.4, rate_range_deg_s=(200.0, 150.0, 100.0))


@pytest.mark.parametrize("law", [LAW, UnboundedLaw(Gains.paper()),
                                 BoundedLaw(Gains.paper(), sign_selection=False)],
                         ids=["bounded", "unbounded", "no-sign-selection"])
@pytest.mark.parametrize("model", list(Model))
def test_every_branch_agrees(monkeypatch: pytest.MonkeyPatch, law: BoundedLaw,
                             model: Model) -> None:
    """Full inertia, substeps, latency, float64 AHRS, bias, both frames, the ground."""
    python, kernel = both(monkeypatch, ODD_SCENARIO, law, ODD_VEHICLE, model=model, seed=11)
    assert_same(python, kernel)
    assert np.abs(kernel.disturbance_nm).max() > 0.0
    if model is Model.QUADROTOR:  # it met the ground and rested on it
        assert (kernel.position_m[:, 2] == 0.0).sum() > 10


def test_the_environment_variable_keeps_the_python_loop(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """BA_KERNEL_SIMULATE=0 flies the Python loop (which counts its steps), =1 the kernel."""
    scenario = SCENARIOS["paper-disturbance"]
    steps = round(scenario.duration_s / VEHICLE.control_period_s)
    monkeypatch.setattr(simulation, "_PYTHON_STEPS", [0])
    python, kernel = both(monkeypatch, scenario, LAW, VEHICLE)
    assert simulation._PYTHON_STEPS == [steps]  # the kernel's flight added none
    np.testing.assert_array_equal(python.q, kernel.q)


def test_unset_the_kernel_waits_until_it_pays(monkeypatch: pytest.MonkeyPatch) -> None:
    """Numba's first use costs 0.5-1 s: a short run in a process without it stays in Python."""
    monkeypatch.delenv("BA_KERNEL_SIMULATE", raising=False)
    assert simulation.kernel_wanted(10)  # numba is loaded in this process
    monkeypatch.delitem(sys.modules, "numba")
    monkeypatch.setattr(simulation, "_PYTHON_STEPS", [0])
    assert not simulation.kernel_wanted(2281)
    assert simulation.kernel_wanted(simulation.KERNEL_AFTER_STEPS)
    scenario = SCENARIOS["paper-stabilization"]
    simulate(scenario, LAW, VEHICLE, model=Model.RIGID_BODY)
    steps = round(scenario.duration_s / VEHICLE.control_period_s)
    assert simulation._PYTHON_STEPS == [steps]  # flown on the Python loop, counted
    monkeypatch.setattr(simulation, "_PYTHON_STEPS", [simulation.KERNEL_AFTER_STEPS - 100])
    assert simulation.kernel_wanted(100)
    for forced, wanted in (("1", True), ("0", False)):
        monkeypatch.setenv("BA_KERNEL_SIMULATE", forced)
        assert simulation.kernel_wanted(10) is wanted


def test_what_the_kernel_does_not_fly_stays_on_the_python_loop() -> None:
    stand = dataclasses.replace(SCENARIOS["paper-stabilization"], test_stand=True)
    profile = dataclasses.replace(SCENARIOS["paper-stabilization"], reference=Profile(
        segments=(Segment(0.0, thrust=0.6),)))
    quad = Model.QUADROTOR
    assert not kernel_simulate.kernel_supported(stand, LAW, quad)
    assert not kernel_simulate.kernel_supported(profile, LAW, quad)

    class Other(BoundedLaw):
        pass

    assert not kernel_simulate.kernel_supported(SCENARIOS["paper-stabilization"],
                                                Other(Gains.paper()), quad)
