"""The paper's acceptance: the experiments of section 5 and Corollaries 1 and 2, in SITL.

Every run is the 76 Hz sampled-data loop of :func:`sitl.simulation.simulate`.  Measured
values (seed 0) are quoted next to each bound.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains, UnboundedLaw
from sitl.metrics import euler_error_deg, geodesic_error_deg, settle_time_s, summarize
from sitl.scenarios import SCENARIOS
from sitl.simulation import Model, Trajectory, simulate

VEHICLE = load_vehicle()
PAPER = Gains.paper()
GMAX = np.array(PAPER.gamma_max_nm)
RHO = np.array(PAPER.rho_rad_s)
MODELS = [Model.RIGID_BODY, Model.QUADROTOR]


@cache
def run(name: str, model: Model, noise: bool, seed: int = 0,
        law: str = "bounded") -> tuple[Trajectory, dict]:
    law_obj = (BoundedLaw if law == "bounded" else UnboundedLaw)(PAPER)
    traj = simulate(SCENARIOS[name], law_obj, VEHICLE, model=model, seed=seed, noise=noise)
    return traj, summarize(traj)


def test_scenarios_exist() -> None:
    assert {"paper-stabilization", "paper-disturbance", "paper-tracking", "gyro-saturation",
            "slew-limit"} <= set(SCENARIOS)


# --- 5.1 stabilisation --------------------------------------------------------------------


def test_stabilization_initial_condition_is_figure3() -> None:
    s = SCENARIOS["paper-stabilization"]
    assert s.init_euler_deg == (-28.0, 13.0, -23.0)
    traj, _ = run("paper-stabilization", Model.RIGID_BODY, False)
    np.testing.assert_allclose(np.degrees(quat.to_euler_zyx(traj.q[0])), (-28.0, 13.0, -23.0),
                               atol=1e-9)
    np.testing.assert_allclose(traj.q[0], quat.from_euler_zyx(*np.radians(s.init_euler_deg)),
                               atol=1e-15)
    assert traj.t_s[1] - traj.t_s[0] == pytest.approx(1.0 / 76.0)


@pytest.mark.parametrize(("model", "noise"), [(Model.RIGID_BODY, False),
                                              (Model.QUADROTOR, False),
                                              (Model.QUADROTOR, True)])
def test_stabilization_settles_in_1_5_s(model: Model, noise: bool) -> None:
    # Section 5.1: "the stabilization is achieved in 1.5 sec".  Measured 1.55 s (rigid body),
    # 1.54 s (quadrotor, with and without noise) by the 5-deg Euler criterion.
    _, s = run("paper-stabilization", model, noise)
    assert s["settle_time_euler_s"] is not None
    assert 1.2 <= s["settle_time_euler_s"] <= 1.8
    assert s["torque_bound_violations"] == 0
    assert s["final_error_deg"] < 1.0  # measured 0.13-0.23 deg at 5 s
    assert s["fault_samples"] == 0
    assert np.all(np.abs(s["max_abs_torque_nm"]) <= GMAX)


def test_stabilization_rigid_body_applies_the_law_torque() -> None:
    traj, _ = run("paper-stabilization", Model.RIGID_BODY, False)
    np.testing.assert_array_equal(traj.applied_nm, traj.gamma_nm)
    assert np.all(np.abs(traj.gamma_nm) <= GMAX)


def test_stabilization_quadrotor_rotors_within_limits() -> None:
    traj, _ = run("paper-stabilization", Model.QUADROTOR, True)
    assert traj.motor_commands.min() >= 0.0 and traj.motor_commands.max() <= 1.0
    assert traj.rotor_speeds_rad_s.max() <= VEHICLE.geometry.max_speed_rad_s + 1e-9
    # altitude roughly held at the hover thrust (torques only; no altitude loop)
    assert np.all(np.isfinite(traj.position_m))


# --- 5.2 disturbance rejection ------------------------------------------------------------


def test_disturbance_scenario_has_both_signs_on_each_axis() -> None:
    dists = SCENARIOS["paper-disturbance"].disturbances
    torques = np.array([d.torque_nm for d in dists])
    for axis in range(3):
        assert (torques[:, axis] > 0).any() and (torques[:, axis] < 0).any()
    # after the stabilisation (5.1 settles in 1.5 s)
    assert min(d.start_s for d in dists) >= 1.5
    assert max(d.start_s + d.duration_s for d in dists) < SCENARIOS["paper-disturbance"].duration_s


@pytest.mark.parametrize(("model", "noise"), [(m, n) for m in MODELS for n in (False, True)])
def test_disturbance_yaw_torque_reaches_its_bound(model: Model, noise: bool) -> None:
    traj, s = run("paper-disturbance", model, noise)
    # Figure 8: Gamma3 reaches +-0.15 N m and never exceeds it.
    assert s["max_abs_torque_nm"][2] == pytest.approx(0.15, abs=1e-9)
    assert s["torque_bound_violations"] == 0
    assert np.abs(traj.gamma_nm).max(axis=0) == pytest.approx(s["max_abs_torque_nm"])
    assert np.all(np.abs(traj.gamma_nm) <= GMAX)
    assert (traj.gamma_nm[:, 2] >= 0.15 - 1e-12).any()
    assert (traj.gamma_nm[:, 2] <= -0.15 + 1e-12).any()
    # the disturbances were applied, on each axis in both directions
    for axis in range(3):
        assert traj.disturbance_nm[:, axis].max() > 0 and traj.disturbance_nm[:, axis].min() < 0
    # re-settles: measured final error 0.03-0.19 deg
    assert s["final_error_deg"] < 5.0
    assert s["settle_time_s"] is not None and s["settle_time_s"] < SCENARIOS[
        "paper-disturbance"].duration_s


@pytest.mark.parametrize("model", MODELS)
def test_unbounded_law_violates_bounds_on_disturbance(model: Model) -> None:
    # The comparison that motivates the paper: (31) without saturation exceeds 0.15 N m in yaw
    # (measured max |Gamma3| 0.166 N m rigid body, 0.179 N m quadrotor).
    _, s = run("paper-disturbance", model, False, law="unbounded")
    assert s["torque_bound_violations"] > 0
    assert s["max_abs_torque_nm"][2] > 0.15


# --- 5.3 tracking -------------------------------------------------------------------------


@pytest.mark.parametrize(("model", "noise"), [(m, n) for m in MODELS for n in (False, True)])
def test_tracking_follows_sinusoidal_yaw(model: Model, noise: bool) -> None:
    traj, s = run("paper-tracking", model, noise)
    t = traj.t_s
    reference = 9.0 + 9.0 * np.sin(np.pi * t / 15.0)
    np.testing.assert_allclose(np.degrees(quat.to_euler_zyx(traj.q_ref)[:, 2]), reference,
                               atol=1e-9)
    yaw = np.degrees(quat.to_euler_zyx(traj.q)[:, 2])
    after = t >= 5.0
    # The law has no rate feed-forward: in steady tracking omega3 ~ psi_ref_dot gives a lag
    # error 2 qe3 ~ 2 psi_ref_dot / rho3 = 2 (9 pi / 15 deg/s) / 1.74 = 2.17 deg at most.
    # Measured 2.15 deg (no noise), 2.18 deg (noise).  Bound 2.5 deg.
    assert np.abs(yaw[after] - reference[after]).max() < 2.5
    err = euler_error_deg(traj.q, traj.q_ref)
    assert np.abs(err[after, 0:2]).max() < 0.5  # roll, pitch held: measured 0.12 deg
    assert s["torque_bound_violations"] == 0


# --- Corollary 1: slew-rate limits --------------------------------------------------------


def test_slew_limit_scenario_starts_inside_rho() -> None:
    s = SCENARIOS["slew-limit"]
    w0 = np.radians(s.init_rates_deg_s)
    assert np.all(np.abs(w0) <= RHO) and np.all(np.abs(w0) > 0.8 * RHO)


@pytest.mark.parametrize(("model", "noise"), [(m, n) for m in MODELS for n in (False, True)])
def test_corollary1_rates_stay_within_rho(model: Model, noise: bool) -> None:
    # Started inside |omega_i| <= rho_i, the rates stay inside.  Measured max_rate_over_rho
    # 0.900 (rigid body, the initial value) and 0.918 (quadrotor: motor lag and the
    # gyroscopic couple); no tolerance needed above 1.
    traj, s = run("slew-limit", model, noise)
    assert max(s["max_rate_over_rho"]) <= 1.0
    assert np.all(np.abs(traj.omega_rad_s) <= RHO)
    assert s["final_error_deg"] < 2.0  # converges too (measured 0.23-0.33 deg at 6 s)


@pytest.mark.parametrize("model", MODELS)
def test_corollary1_rates_enter_rho_set_in_finite_time(model: Model) -> None:
    # Started outside (gyro-saturation: 400, -400, 300 deg/s), the rates enter the rho set and
    # stay there; measured entry at 0.38 s (rigid body) and 0.59 s (quadrotor).
    traj, _ = run("gyro-saturation", model, True)
    inside = np.all(np.abs(traj.omega_rad_s) <= RHO, axis=1)
    assert not inside[0]
    t1 = traj.t_s[np.flatnonzero(~inside)[-1] + 1]
    assert t1 < 1.0


# --- Corollary 2: rate-gyro saturation ----------------------------------------------------


def test_gyro_saturation_scenario_exceeds_gyro_range() -> None:
    s = SCENARIOS["gyro-saturation"]
    assert s.rate_range_deg_s is not None
    rng = np.array(s.rate_range_deg_s)
    assert np.all(np.abs(s.init_rates_deg_s) > rng)
    # rho_i = omega_bar_i - eps < the gyro range (Corollary 2)
    assert np.all(np.degrees(RHO) < rng)


@pytest.mark.parametrize(("model", "noise"), [(m, n) for m in MODELS for n in (False, True)])
def test_corollary2_converges_despite_gyro_saturation(model: Model, noise: bool) -> None:
    traj, s = run("gyro-saturation", model, noise)
    top = math.radians(250.0)
    meas = np.abs(traj.omega_meas_rad_s)
    # the AHRS saturates at its range on every axis (float32 of 250 deg/s)
    np.testing.assert_allclose(meas.max(axis=0), top, rtol=1e-7)
    assert meas.max() <= float(np.float32(top))
    assert np.all(np.abs(traj.omega_rad_s[0]) > top)  # truth beyond the range
    assert s["final_error_deg"] < 2.0  # measured 0.03-0.10 deg at 8 s
    assert s["torque_bound_violations"] == 0


# --- determinism --------------------------------------------------------------------------


def test_same_seed_identical_trajectories() -> None:
    a, _ = run("paper-disturbance", Model.QUADROTOR, True, seed=11)
    law = BoundedLaw(PAPER)
    b = simulate(SCENARIOS["paper-disturbance"], law, VEHICLE, model=Model.QUADROTOR, seed=11)
    for name in ("t_s", "q", "omega_rad_s", "q_meas", "omega_meas_rad_s", "gamma_nm",
                 "applied_nm", "motor_commands", "rotor_speeds_rad_s", "position_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_different_seed_different_trajectories() -> None:
    a, _ = run("paper-stabilization", Model.QUADROTOR, True, seed=1)
    b, _ = run("paper-stabilization", Model.QUADROTOR, True, seed=2)
    assert not np.array_equal(a.q_meas, b.q_meas)
    assert not np.array_equal(a.q, b.q)
    assert not np.array_equal(a.gamma_nm, b.gamma_nm)


def test_without_noise_seed_is_irrelevant() -> None:
    a, _ = run("paper-stabilization", Model.QUADROTOR, False, seed=1)
    b, _ = run("paper-stabilization", Model.QUADROTOR, False, seed=2)
    np.testing.assert_array_equal(a.q, b.q)


# --- the metrics the acceptance relies on -------------------------------------------------


def test_settle_time_definition() -> None:
    t = np.arange(6) * 0.5
    assert settle_time_s(t, np.array([True, True, False, True, False, False])) == 2.0
    assert settle_time_s(t, np.zeros(6, dtype=bool)) == 0.0
    assert settle_time_s(t, np.array([False] * 5 + [True])) is None


def test_error_metrics() -> None:
    q = quat.from_euler_zyx(np.radians([0.0, 0.0]), np.radians([0.0, 0.0]),
                            np.radians([179.0, 10.0]))
    ref = quat.from_euler_zyx(np.radians([0.0, 0.0]), np.radians([0.0, 0.0]),
                              np.radians([-179.0, 0.0]))
    np.testing.assert_allclose(euler_error_deg(q, ref)[:, 2], [-2.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(geodesic_error_deg(q, ref), [2.0, 10.0], atol=1e-6)
