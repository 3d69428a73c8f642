"""The verdicts of ``[expect]`` on synthetic trajectories: each expectation passes and fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains, lyapunov_w
from sitl.disturbance import Disturbance
from sitl.expectations import (
    LYAPUNOV_TOL_J,
    Expect,
    ExpectError,
    Verdict,
    judge,
    lyapunov_rise_j,
    passed,
)
from sitl.scenarios import Scenario
from sitl.simulation import Model, Trajectory

VEHICLE = load_vehicle()
GAINS = Gains.paper()
T = np.arange(0, 381) / 76.0  # 5 s at 76 Hz


def roll_q(roll_deg: np.ndarray) -> np.ndarray:
    return np.array([quat.from_euler_deg((float(r), 0.0, 0.0)) for r in roll_deg])


def traj(roll_deg: np.ndarray, *, omega: np.ndarray | None = None,
         gamma: np.ndarray | None = None, height_m: np.ndarray | None = None,
         model: Model = Model.QUADROTOR, disturbances: tuple[Disturbance, ...] = (),
         q_ref: np.ndarray | None = None) -> Trajectory:
    n = len(T)
    nan3 = np.full((n, 3), np.nan)
    z = -(np.full(n, 10.0) if height_m is None else height_m)
    return Trajectory(
        scenario=Scenario("synthetic", "", 5.0, disturbances=disturbances), model=model,
        law=BoundedLaw(GAINS), vehicle=VEHICLE, seed=0, noise=False, t_s=T,
        q=roll_q(roll_deg), omega_rad_s=np.zeros((n, 3)) if omega is None else omega,
        q_ref=np.tile(quat.IDENTITY, (n, 1)) if q_ref is None else q_ref, q_meas=nan3,
        omega_meas_rad_s=nan3, demand_nm=nan3,
        gamma_nm=np.zeros((n, 3)) if gamma is None else gamma, applied_nm=nan3,
        disturbance_nm=np.zeros((n, 3)), fault=np.zeros(n, dtype=bool),
        motor_commands=np.full((n, 4), np.nan), rotor_speeds_rad_s=np.full((n, 4), np.nan),
        position_m=np.column_stack([np.zeros(n), np.zeros(n), z]))


DECAY = 20.0 * np.exp(-T / 0.5)  # roll error 20 deg decaying: within 5 deg after 0.69 s


def one(tr: Trajectory, **kwargs: object) -> Verdict:
    (v,) = judge(tr, Expect(**kwargs))  # type: ignore[arg-type]
    return v


def test_settle_time_pass_fail_and_never() -> None:
    settle = 0.5 * math.log(20.0 / 5.0)
    v = one(traj(DECAY), settle_time_s_max=1.0)
    assert v.passed and v.key == "settle_time_s_max"
    assert v.measured == pytest.approx(settle, abs=1.0 / 76.0)
    assert v.text.startswith("settle_time_s_max: ") and v.text.endswith(": pass")
    v = one(traj(DECAY), settle_time_s_max=0.5)
    assert not v.passed and v.text.endswith(": FAIL") and "> 0.5 s" in v.text
    v = one(traj(np.full(len(T), 10.0)), settle_time_s_max=4.0)
    assert not v.passed and v.measured is None and "never settles" in v.text


def test_final_error_and_error_after() -> None:
    tr = traj(DECAY)
    assert one(tr, final_error_deg_max=0.01).passed
    v = one(tr, final_error_deg_max=0.0)
    assert not v.passed and v.measured == pytest.approx(20.0 * math.exp(-10.0), rel=1e-3)
    v = one(tr, max_error_after_s=1.0, max_error_deg_max=3.0)
    assert v.passed and v.key == "max_error_deg_after_s"
    assert v.measured == pytest.approx(20.0 * math.exp(-2.0), rel=1e-3)
    assert not one(tr, max_error_after_s=0.5, max_error_deg_max=3.0).passed
    # Nothing to judge after the end of the run is not a pass.
    v = one(tr, max_error_after_s=float(T[-1]) + 1.0, max_error_deg_max=3.0)
    assert not v.passed and v.measured is None and "no sample to judge" in v.text


def test_torque_bound_violations() -> None:
    gamma = np.zeros((len(T), 3))
    assert one(traj(DECAY, gamma=gamma), torque_bound_violations=0).passed
    gamma[10:13, 2] = GAINS.gamma_max_nm[2] * 1.01
    gamma[20, 2] = GAINS.gamma_max_nm[2]  # at the bound is within it
    v = one(traj(DECAY, gamma=gamma), torque_bound_violations=0)
    assert not v.passed and v.measured == 3.0
    assert one(traj(DECAY, gamma=gamma), torque_bound_violations=3).passed


def test_max_rate_over_rho() -> None:
    omega = np.zeros((len(T), 3))
    omega[5, 2] = -0.9 * GAINS.rho_rad_s[2]
    v = one(traj(DECAY, omega=omega), max_rate_over_rho=1.0)
    assert v.passed and v.measured == pytest.approx(0.9)
    omega[6, 0] = 1.2 * GAINS.rho_rad_s[0]
    v = one(traj(DECAY, omega=omega), max_rate_over_rho=1.0)
    assert not v.passed and v.measured == pytest.approx(1.2)


def test_no_ground_contact() -> None:
    height = np.linspace(10.0, 0.5, len(T))
    v = one(traj(DECAY, height_m=height), no_ground_contact=True)
    assert v.passed and v.measured == pytest.approx(0.5)
    height[-5:] = 0.0  # resting on the plane: a contact
    v = one(traj(DECAY, height_m=height), no_ground_contact=True)
    assert not v.passed and v.measured == 0.0 and "no_ground_contact" in v.text
    v = one(traj(DECAY, height_m=np.zeros(len(T)), model=Model.RIGID_BODY),
            no_ground_contact=True)
    assert v.passed and v.measured is None


def test_lyapunov_decreasing_passes_rising_fails() -> None:
    v = one(traj(DECAY), lyapunov_nonincreasing=True)
    assert v.passed and v.measured == 0.0 and v.key == "lyapunov_nonincreasing"
    rising = DECAY.copy()
    rising[200:] = np.linspace(DECAY[200], 10.0, len(T) - 200)  # the error grows again
    v = one(traj(rising), lyapunov_nonincreasing=True)
    assert not v.passed and v.measured is not None and v.measured > LYAPUNOV_TOL_J
    assert v.text.endswith(": FAIL")


def test_lyapunov_is_w_of_eq_27_on_the_true_state() -> None:
    rising = DECAY.copy()
    rising[200:] = np.linspace(DECAY[200], 10.0, len(T) - 200)
    tr = traj(rising, model=Model.RIGID_BODY)
    w = lyapunov_w(quat.error_batch(tr.q, tr.q_ref), tr.omega_rad_s, VEHICLE.inertia_kg_m2,
                   GAINS.kappa)
    rise, allowed, judged = lyapunov_rise_j(tr)
    assert rise == pytest.approx(float(w[-1] - w[200:].min()))
    assert judged == len(T) - 1 and allowed > LYAPUNOV_TOL_J


def test_lyapunov_excludes_pushes_and_reference_changes() -> None:
    rising = DECAY.copy()
    rising[200:230] = np.linspace(DECAY[200], 10.0, 30)  # pushed from 200/76 s for 30 periods
    rising[230:] = 10.0 * np.exp(-(T[230:] - T[230]) / 0.5)
    push = Disturbance(start_s=float(T[200]), duration_s=30.0 / 76.0, torque_nm=(0.1, 0.0, 0.0))
    assert not one(traj(rising), lyapunov_nonincreasing=True).passed
    assert one(traj(rising, disturbances=(push,)), lyapunov_nonincreasing=True).passed
    q_ref = np.tile(quat.IDENTITY, (len(T), 1))  # the same growth as a reference step
    step = np.array(quat.from_euler_deg((-10.0, 0.0, 0.0)))
    q_ref[230:] = step
    errors = np.concatenate([DECAY[:230], -10.0 + 10.0 * np.exp(-(T[230:] - T[230]) / 0.5)])
    assert one(traj(errors, q_ref=q_ref), lyapunov_nonincreasing=True).passed


def test_lyapunov_on_a_moving_reference_has_nothing_to_judge() -> None:
    q_ref = np.array([quat.from_euler_deg((0.0, 0.0, 9.0 * math.sin(t))) for t in T])
    v = one(traj(DECAY, q_ref=q_ref), lyapunov_nonincreasing=True)
    assert v.passed and v.measured is None and "no stretch" in v.text


def test_judge_order_empty_and_passed() -> None:
    expect = Expect(settle_time_s_max=1.0, final_error_deg_max=1.0, max_error_after_s=1.0,
                    max_error_deg_max=3.0, torque_bound_violations=0, max_rate_over_rho=1.0,
                    lyapunov_nonincreasing=True, no_ground_contact=True)
    verdicts = judge(traj(DECAY), expect)
    assert [v.key for v in verdicts] == [
        "settle_time_s_max", "final_error_deg_max", "max_error_deg_after_s",
        "torque_bound_violations", "max_rate_over_rho", "lyapunov_nonincreasing",
        "no_ground_contact"]
    assert passed(verdicts) and passed(())
    assert not passed((*verdicts, one(traj(DECAY), settle_time_s_max=0.1)))
    assert Expect().is_empty and not expect.is_empty and judge(traj(DECAY), Expect()) == ()
    assert Expect.from_table(expect.to_table()) == expect
    assert verdicts[0].as_dict()["key"] == "settle_time_s_max"


def test_judge_reads_only_telemetry_columns() -> None:
    """A gcs.fly trajectory: applied torque and rotor speeds NaN, only z of the position."""
    tr = traj(DECAY)
    assert np.isnan(tr.applied_nm).all() and np.isnan(tr.rotor_speeds_rad_s).all()
    expect = Expect(settle_time_s_max=1.0, torque_bound_violations=0, max_rate_over_rho=1.0,
                    lyapunov_nonincreasing=True, no_ground_contact=True)
    assert passed(judge(tr, expect))


@pytest.mark.parametrize(("table", "needle"), [
    ({"settle": 1.0}, "expect.settle: unknown key"),
    ({"settle_time_s_max": True}, "must be a finite number"),
    ({"final_error_deg_max": math.inf}, "must be a finite number"),
    ({"torque_bound_violations": True}, "must be an integer >= 0"),
])
def test_from_table_refusals(table: dict, needle: str) -> None:
    with pytest.raises(ExpectError, match=needle):
        Expect.from_table(table)
