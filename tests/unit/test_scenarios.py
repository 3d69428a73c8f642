"""The paper's acceptance: the experiments of section 5 and Corollaries 1 and 2, in SITL.

Every run is the 76 Hz sampled-data loop of :func:`sitl.simulation.simulate`.  Measured
values (seed 0) are quoted next to each bound.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains, UnboundedLaw
from sitl.disturbance import Disturbance
from sitl.metrics import euler_error_deg, geodesic_error_deg, settle_time_s, summarize
from sitl.scenarios import SCENARIOS, Reference, Scenario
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


# --- the built-ins as shipped files ----------------------------------------------------------


def _todays_builtins() -> dict[str, Scenario]:
    """The five scenarios as they were written in code before they became files."""
    pulses = [(0.05, 0.0, 0.0), (-0.05, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, -0.05, 0.0),
              (0.0, 0.0, 0.3), (0.0, 0.0, -0.3)]
    tilt = (-28.0, 13.0, -23.0)
    return {s.name: s for s in (
        Scenario(name="paper-stabilization",
                 description="Section 5.1: stabilise from roll -28, pitch 13, yaw -23 deg "
                 "(Figs. 3-5).", duration_s=5.0, init_euler_deg=tilt),
        Scenario(name="paper-disturbance",
                 description="Section 5.2: torque pulses on each axis, both signs, after "
                 "stabilisation; the yaw torque reaches its bound (Figs. 6-8).",
                 duration_s=30.0, init_euler_deg=tilt,
                 disturbances=tuple(Disturbance(start_s=5.0 + 4.0 * i, duration_s=0.25,
                                                torque_nm=torque)
                                    for i, torque in enumerate(pulses)),
                 altitude_m=100.0),
        Scenario(name="paper-tracking",
                 description="Section 5.3: yaw reference 9 + 9 sin(pi t / 15) deg (Fig. 9).",
                 duration_s=60.0,
                 reference=Reference(offset_deg=(0.0, 0.0, 9.0),
                                     amplitude_deg=(0.0, 0.0, 9.0), period_s=30.0)),
        Scenario(name="gyro-saturation",
                 description="Corollary 2: initial rates of 400, -400, 300 deg/s beyond a "
                 "250 deg/s rate-gyro range (rho_i below the range); the loop still "
                 "converges.", duration_s=8.0, init_euler_deg=tilt,
                 init_rates_deg_s=(400.0, -400.0, 300.0),
                 rate_range_deg_s=(250.0, 250.0, 250.0), altitude_m=50.0),
        Scenario(name="slew-limit",
                 description="Corollary 1: rates start at 90 % of rho_i, away from the "
                 "target; they stay within |omega_i| <= rho_i.", duration_s=6.0,
                 init_euler_deg=tilt,
                 init_rates_deg_s=(-0.9 * math.degrees(4.2), 0.9 * math.degrees(4.2),
                                   -0.9 * math.degrees(1.74)), altitude_m=60.0),
    )}


def test_builtin_files_are_todays_scenarios() -> None:
    today = _todays_builtins()
    assert set(SCENARIOS) == set(today)
    for name, scenario in today.items():
        assert SCENARIOS[name] == scenario, name
        assert type(SCENARIOS[name].reference) is Reference


@pytest.mark.parametrize("name", ["paper-stabilization", "paper-disturbance", "paper-tracking",
                                  "gyro-saturation", "slew-limit"])
def test_builtin_expectations_pass_on_both_models(name: str) -> None:
    from sitl.expectations import judge, passed
    from sitl.scenario_files import resolve_scenario

    expect = resolve_scenario(name).expect
    assert not expect.is_empty and expect.torque_bound_violations == 0
    for model in MODELS:
        traj, _ = run(name, model, True)
        verdicts = judge(traj, expect)
        assert passed(verdicts), [v.text for v in verdicts if not v.passed]


def test_stabilization_still_settles_in_1_539_s() -> None:
    _, s = run("paper-stabilization", Model.QUADROTOR, True)
    assert s["settle_time_euler_s"] == pytest.approx(1.539474, abs=1e-6)


# --- profiles, thrust, height hold and the test stand in process -----------------------------


def _fly(scenario: Scenario, model: Model = Model.QUADROTOR) -> Trajectory:
    return simulate(scenario, BoundedLaw(PAPER), VEHICLE, model=model, seed=0, noise=True)


def _height(traj: Trajectory) -> np.ndarray:
    return -traj.position_m[:, 2]


def test_a_level_profile_flies_as_the_plain_reference() -> None:
    from sitl.reference_profile import Profile, Segment

    base = Scenario("level", "", 2.0, init_euler_deg=(-28.0, 13.0, -23.0))
    a = _fly(base)
    b = _fly(dataclasses.replace(base, reference=Profile((Segment(0.5, roll_deg=0.0),))))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.position_m, b.position_m)


def test_thrust_per_segment() -> None:
    from sitl.reference_profile import Profile, Segment

    hover = VEHICLE.hover_thrust_n / VEHICLE.geometry.max_thrust_n
    up = Profile((Segment(1.0, thrust=hover + 0.1), Segment(3.0, thrust=hover - 0.1)))
    traj = _fly(Scenario("thrust", "", 5.0, reference=up))
    h = _height(traj)
    at = {s: int(round(s * 76)) for s in (1.0, 3.0, 5.0)}
    level = _height(_fly(Scenario("hover", "", 1.0)))
    assert abs(level[-1] - 10.0) < 0.05  # hover thrust holds a level vehicle
    assert abs(h[at[1.0]] - 10.0) < 0.05
    assert h[at[3.0]] > h[at[1.0]] + 1.0  # climbs at +0.1 of full thrust
    vz = np.diff(h) * 76.0
    assert vz[at[5.0] - 1] < vz[at[3.0] + 30]  # then decelerates


def test_hold_height_holds_a_tilted_vehicle_up() -> None:
    from sitl.reference_profile import Profile, Segment

    def tilt(hold: bool | None) -> Profile:
        return Profile((Segment(1.0, roll_deg=25.0, hold_height=hold),))

    held = _height(_fly(Scenario("hold", "", 8.0, reference=tilt(True))))
    free = _height(_fly(Scenario("hover", "", 8.0, reference=tilt(None))))
    assert np.abs(held[76:] - held[76]).max() < 0.5
    assert free[-1] < free[76] - 3.0  # at hover thrust the tilted vehicle sinks


def test_test_stand_locks_translation_not_attitude() -> None:
    base = Scenario("stand", "", 3.0, init_euler_deg=(-28.0, 13.0, -23.0), altitude_m=0.0)
    stand = _fly(dataclasses.replace(base, test_stand=True))
    np.testing.assert_array_equal(stand.position_m, np.zeros_like(stand.position_m))
    free = _fly(dataclasses.replace(base, altitude_m=50.0))  # the same turn in the air
    np.testing.assert_allclose(stand.q, free.q, atol=1e-12)
    with pytest.raises(ValueError, match="test_stand"):
        _fly(dataclasses.replace(base, test_stand=True), Model.RIGID_BODY)
