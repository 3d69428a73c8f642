"""The ``[expect]`` table of a scenario file and its verdicts on a trajectory (pure, no I/O).

Every key is optional; each one given is judged on the trajectory and gives one
:class:`Verdict` named by its key:

* ``settle_time_s_max`` (s): the settling time by the paper's Euler criterion (every ZYX
  Euler angle error within 5 deg from then to the end, ``settle_time_euler_s`` of the
  summary) is at most this; a run that never settles fails;
* ``final_error_deg_max`` (deg): the geodesic attitude error (eq. (7)) at the last sample;
* ``max_error_deg_after_s = { after_s, max_deg }``: the geodesic error at every sample from
  ``after_s`` on is at most ``max_deg``;
* ``torque_bound_violations`` (count): samples where a commanded torque exceeds its bound
  ``|Gamma_i| > gamma_max_i`` are at most this many (0: the bound of eq. (10) holds);
* ``max_rate_over_rho``: ``max_i max_t |omega_i| / rho_i`` is at most this (1: Corollary 1's
  slew-rate limit holds);
* ``lyapunov_nonincreasing = true``: W of eq. (27), ``1/2 omega^T J omega + 2 kappa
  (1 - |q_e0|)`` on the TRUE state and the error quaternion to the reference, does not
  rise by more than :data:`LYAPUNOV_TOL_J` + :data:`LYAPUNOV_REL_TOL` W above its running
  minimum (after the rotors' lag, :data:`LYAPUNOV_LAG_WINDOWS`), over each stretch where
  the reference holds still and no disturbance torque acts (a reference step or a push
  may raise W: the theorem is about the undisturbed regulation);
* ``no_ground_contact = true``: the height ``-z`` stays above 0 (:mod:`sitl.ground`: the
  plane is at ``z = 0``; touching it is a contact).  The rigid body has no translation and
  passes.

The verdicts read only ``t_s``, ``q``, ``q_ref``, ``omega_rad_s``, ``gamma_nm`` and
``position_m[:, 2]`` of the trajectory, so they judge the flights of ``gcs fly`` gathered
from telemetry as well as the in-process ones.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from autopilot import quaternion as quat
from autopilot.law import lyapunov_w
from sitl.plant import Model

if TYPE_CHECKING:  # numpy and the metrics are imported by the judging, not by [expect]
    from sitl.simulation import Trajectory

LYAPUNOV_TOL_J = 1e-6
"""How far W (eq. (27)) may rise above its running minimum (J), plus
:data:`LYAPUNOV_REL_TOL` times W at the start of the stretch.  The loop is sampled at the
AHRS rate, fed the AHRS's noisy estimate, and on the quadrotor the rotors deliver the
torque through their lag and limits, so W of the true state is not strictly monotone.
Measured on the built-in scenarios (quadrotor and rigid body, seeds 0..4, noise on): the
largest rise without a disturbance is 2.1e-7 J, near the end of a run where W has fallen
to the noise floor (about 1e-7 J; without noise below 1e-9 J); after the 0.3 N m yaw pulses
of paper-disturbance, with the yaw torque at its bound, the quadrotor's W rises by up to
4.9e-6 J from W = 0.064 J (7.7e-5 of it: 0.45 of the rise allowed), the rigid body's
only by the noise floor's 1.5e-7 J."""
LYAPUNOV_REL_TOL = 2e-4
"""The part of W at the start of a stretch that W may rise by (see :data:`LYAPUNOV_TOL_J`)."""
LYAPUNOV_LAG_WINDOWS = 5.0
"""On the quadrotor the first this many motor time constants of a stretch are not judged:
after a reference step or the end of a push the rotors still deliver, through their lag,
the torque of before the change (the law's new torque decreases W, the delivered one need
not).  Measured: a 20 deg roll step raises W by 8.6e-6 J in the 40 ms after it (0.03 s
motor lag), then W decreases."""
_BOUND_TOL = 1e-9
_HALF_US = 0.5e-6

KEYS = ("settle_time_s_max", "final_error_deg_max", "max_error_deg_after_s",
        "torque_bound_violations", "max_rate_over_rho", "lyapunov_nonincreasing",
        "no_ground_contact")


class ExpectError(ValueError):
    """An ``[expect]`` value that cannot be judged: ``KEY: RULE`` (the file adds its name)."""


@dataclass(frozen=True, slots=True)
class Expect:
    """The ``[expect]`` table (None or False: not judged); see the module docstring."""

    settle_time_s_max: float | None = None
    final_error_deg_max: float | None = None
    max_error_after_s: float | None = None
    max_error_deg_max: float | None = None
    torque_bound_violations: int | None = None
    max_rate_over_rho: float | None = None
    lyapunov_nonincreasing: bool = False
    no_ground_contact: bool = False

    @property
    def is_empty(self) -> bool:
        """True when nothing is to be judged."""
        return self == Expect()

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> Expect:
        """Parse an ``[expect]`` table; :class:`ExpectError` ``expect.KEY: RULE``."""
        for key in sorted(set(table) - set(KEYS)):
            raise ExpectError(f"expect.{key}: unknown key (known: {', '.join(KEYS)})")
        out: dict[str, Any] = {}
        for key in ("settle_time_s_max", "final_error_deg_max", "max_rate_over_rho"):
            if key in table:
                out[key] = _limit(f"expect.{key}", table[key])
        if "max_error_deg_after_s" in table:
            sub = table["max_error_deg_after_s"]
            name = "expect.max_error_deg_after_s"
            if not isinstance(sub, dict):
                raise ExpectError(f"{name}: must be a table {{ after_s = S, max_deg = D }}, "
                                  f"got {sub!r}")
            for key in sorted(set(sub) - {"after_s", "max_deg"}):
                raise ExpectError(f"{name}.{key}: unknown key (known: after_s, max_deg)")
            for key in ("after_s", "max_deg"):
                if key not in sub:
                    raise ExpectError(f"{name}.{key}: missing (give after_s and max_deg)")
            out["max_error_after_s"] = _limit(f"{name}.after_s", sub["after_s"])
            out["max_error_deg_max"] = _limit(f"{name}.max_deg", sub["max_deg"])
        if "torque_bound_violations" in table:
            v = table["torque_bound_violations"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ExpectError(f"expect.torque_bound_violations: must be an integer >= 0, "
                                  f"got {v!r}")
            out["torque_bound_violations"] = v
        for key in ("lyapunov_nonincreasing", "no_ground_contact"):
            if key in table:
                if not isinstance(table[key], bool):
                    raise ExpectError(f"expect.{key}: must be true or false, "
                                      f"got {table[key]!r}")
                out[key] = table[key]
        return cls(**out)

    def to_table(self) -> dict[str, Any]:
        """The ``[expect]`` table this was parsed from (keys judged only)."""
        out: dict[str, Any] = {}
        for key in ("settle_time_s_max", "final_error_deg_max"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.max_error_after_s is not None:
            out["max_error_deg_after_s"] = {"after_s": self.max_error_after_s,
                                            "max_deg": self.max_error_deg_max}
        for key in ("torque_bound_violations", "max_rate_over_rho"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        for key in ("lyapunov_nonincreasing", "no_ground_contact"):
            if getattr(self, key):
                out[key] = True
        return out


def _limit(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(float(value)):
        raise ExpectError(f"{key}: must be a finite number, got {value!r}")
    if value < 0:
        raise ExpectError(f"{key}: must be >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True, slots=True)
class Verdict:
    """One expectation judged: its key, pass or fail, the figure measured and the rule."""

    key: str
    passed: bool
    measured: float | None
    limit: str
    text: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form (the ``expectations`` list of the summaries)."""
        return asdict(self)


def _verdict(key: str, ok: bool, measured: float | None, shown: str, limit: str) -> Verdict:
    return Verdict(key, bool(ok), measured, limit,
                   f"{key}: {shown} {'<=' if ok else '>'} {limit}: {'pass' if ok else 'FAIL'}")


def _g(x: float) -> str:
    return f"{x:.4g}"


def judge(traj: Trajectory, expect: Expect) -> tuple[Verdict, ...]:
    """The verdicts of ``expect`` on ``traj``, in the order of the module docstring."""
    import numpy as np

    from sitl.metrics import SETTLE_BAND_DEG, euler_error_deg, geodesic_error_deg, settle_time_s

    out: list[Verdict] = []
    t = traj.t_s
    geo = geodesic_error_deg(traj.q, traj.q_ref)
    if expect.settle_time_s_max is not None:
        eul = euler_error_deg(traj.q, traj.q_ref)
        settle = settle_time_s(t, np.abs(eul).max(axis=1) > SETTLE_BAND_DEG)
        lim = f"{_g(expect.settle_time_s_max)} s"
        if settle is None:
            out.append(Verdict("settle_time_s_max", False, None, lim,
                               f"settle_time_s_max: never settles (within {SETTLE_BAND_DEG:g} "
                               f"deg) > {lim}: FAIL"))
        else:
            out.append(_verdict("settle_time_s_max", settle <= expect.settle_time_s_max,
                                settle, f"{_g(settle)} s", lim))
    if expect.final_error_deg_max is not None:
        final = float(geo[-1])
        out.append(_verdict("final_error_deg_max", final <= expect.final_error_deg_max, final,
                            f"{_g(final)} deg", f"{_g(expect.final_error_deg_max)} deg"))
    if expect.max_error_after_s is not None and expect.max_error_deg_max is not None:
        after = t >= expect.max_error_after_s - _HALF_US
        lim = f"{_g(expect.max_error_deg_max)} deg after {_g(expect.max_error_after_s)} s"
        if after.any():
            worst = float(geo[after].max())
            out.append(_verdict("max_error_deg_after_s", worst <= expect.max_error_deg_max,
                                worst, f"{_g(worst)} deg", lim))
        else:  # nothing to judge is not a pass
            out.append(Verdict("max_error_deg_after_s", False, None, lim,
                               f"max_error_deg_after_s: no sample to judge after "
                               f"{_g(expect.max_error_after_s)} s: FAIL"))
    gains = traj.law.gains
    if expect.torque_bound_violations is not None:
        gmax = np.array(gains.gamma_max_nm)
        n = int(np.count_nonzero(np.abs(traj.gamma_nm) > gmax + _BOUND_TOL))
        out.append(_verdict("torque_bound_violations", n <= expect.torque_bound_violations,
                            float(n), f"{n} samples", f"{expect.torque_bound_violations}"))
    if expect.max_rate_over_rho is not None:
        ratio = float((np.abs(traj.omega_rad_s).max(axis=0) / np.array(gains.rho_rad_s)).max())
        out.append(_verdict("max_rate_over_rho", ratio <= expect.max_rate_over_rho, ratio,
                            _g(ratio), _g(expect.max_rate_over_rho)))
    if expect.lyapunov_nonincreasing:
        out.append(_lyapunov(traj))
    if expect.no_ground_contact:
        out.append(_ground(traj))
    return tuple(out)


def lyapunov_rise_j(traj: Trajectory) -> tuple[float, float, int]:
    """W (27)'s largest rise above its running minimum, the rise allowed there, samples judged.

    Over each stretch of consecutive samples where the reference does not change and no
    disturbance torque acts (the scenario's schedule, in either frame), the running minimum
    starts again after :data:`LYAPUNOV_LAG_WINDOWS` motor time constants (quadrotor); the
    rise allowed is ``LYAPUNOV_TOL_J + LYAPUNOV_REL_TOL W_start``.  The
    rise returned is the one closest to (or furthest beyond) what is allowed.
    """
    import numpy as np

    t = traj.t_s
    law = traj.law
    w = np.asarray(lyapunov_w(quat.error_batch(traj.q, traj.q_ref), traj.omega_rad_s,
                              traj.vehicle.inertia_kg_m2, law.gains.kappa,
                              sign_selection=law.sign_selection), dtype=float)
    pushed = np.zeros(len(t), dtype=bool)
    for d in traj.scenario.disturbances:
        if any(d.torque_nm):
            start = d.start_s - _HALF_US
            pushed |= (t >= start) & (t < start + d.duration_s)
    same_ref = np.ones(len(t), dtype=bool)
    same_ref[1:] = np.all(traj.q_ref[1:] == traj.q_ref[:-1], axis=1)
    ok = ~pushed & np.isfinite(w)
    grace = LYAPUNOV_LAG_WINDOWS * traj.vehicle.motor_time_constant_s \
        if traj.model is Model.QUADROTOR else 0.0
    worst, allowed_at_worst, judged = 0.0, LYAPUNOV_TOL_J, 0
    run_min, allowed, start_s = math.inf, LYAPUNOV_TOL_J, -math.inf
    for k in range(len(t)):
        if not ok[k]:
            start_s = math.inf
            continue
        if not same_ref[k] or (k > 0 and not ok[k - 1]) or start_s == -math.inf:
            start_s, run_min = float(t[k]), math.inf  # a new stretch
        if t[k] < start_s + grace - _HALF_US:
            continue  # the rotors still deliver the torque of before the change
        wk = float(w[k])
        if run_min == math.inf:
            allowed = LYAPUNOV_TOL_J + LYAPUNOV_REL_TOL * wk
        else:
            rise = wk - run_min
            judged += 1
            if rise / allowed > worst / allowed_at_worst:
                worst, allowed_at_worst = rise, allowed
        run_min = min(run_min, wk)
    return worst, allowed_at_worst, judged


def _lyapunov(traj: Trajectory) -> Verdict:
    rise, allowed, judged = lyapunov_rise_j(traj)
    limit = (f"a rise of W (27) above its running minimum of at most {LYAPUNOV_TOL_J:g} J + "
             f"{LYAPUNOV_REL_TOL:g} W at the stretch's start (sampled loop, AHRS noise; "
             "reference changes, disturbances and the rotors' lag after them excluded)")
    if judged == 0:
        return Verdict("lyapunov_nonincreasing", True, None, limit,
                       "lyapunov_nonincreasing: no stretch with the reference still and no "
                       "disturbance: pass")
    ok = rise <= allowed
    return Verdict("lyapunov_nonincreasing", ok, rise, limit,
                   f"lyapunov_nonincreasing: W rises {rise:.3g} J {'<=' if ok else '>'} "
                   f"{allowed:.3g} J allowed ({judged} samples): {'pass' if ok else 'FAIL'}")


def _ground(traj: Trajectory) -> Verdict:
    limit = "height > 0 m (the ground plane, sitl.ground)"
    if traj.model is Model.RIGID_BODY:
        return Verdict("no_ground_contact", True, None, limit,
                       "no_ground_contact: the rigid body has no translation: pass")
    import numpy as np

    height = -np.asarray(traj.position_m)[:, 2]
    lowest = float(np.nanmin(height)) if np.isfinite(height).any() else math.nan
    ok = bool(lowest > 0.0)
    return Verdict("no_ground_contact", ok, lowest, limit,
                   f"no_ground_contact: lowest height {lowest:.3g} m "
                   f"{'>' if ok else '<='} 0 m: {'pass' if ok else 'FAIL'}")


def passed(verdicts: Iterable[Verdict]) -> bool:
    """True when every verdict passed (an empty list passes)."""
    return all(v.passed for v in verdicts)
