"""The bounded attitude law of Guerrero-Castellanos et al. (2011) and its unbounded twin.

Theorem 1, eq. (11), for the error quaternion ``qe`` (eq. (7)) and body rates ``omega``:

    Gamma_i = -sat_{gamma_max_i}( kappa * omega_i / rho_i + s * kappa * qe_i ),  i = 1, 2, 3

with ``sat_M(x) = clip(x, -M, M)`` (Definition 1) and ``s = 1`` for eq. (11).  With sign
selection (Remark 1, eq. (26); Remark 2, eq. (28) for ``qd != identity``; Proposition 1,
eq. (44), the same law on the quadrotor) ``s = sign(qe0)``, with ``sign(0) = +1`` so that it
matches the Lyapunov function (27); the vehicle then takes the shorter of the two rotations.

Gains (Theorem 1): ``0 < kappa <= min_i(gamma_max_i) / 2`` and ``rho_i > 0``.  Corollary 1:
``rho_i = |omega_i max|`` is the slew-rate limit of axis i; started inside it, the rate stays
inside.  Corollary 2: with a rate gyro that saturates at ``omega_bar_i``, choose
``rho_i = omega_bar_i - eps``.

The unbounded law (31), ``Gamma_i = -kappa/rho_i omega_i - s kappa qe_i``, is the same
expression without the saturation; it is the comparison controller.

Both laws come in two forms with identical arithmetic: :meth:`torque` on plain floats for
the 76 Hz loop, and :meth:`torque_batch` on ``(N, 4)``/``(N, 3)`` arrays for Monte Carlo.

Non-finite input (NaN or infinity in the attitude, rates or reference) never produces a
torque: the output is zero torque on every axis with ``fault = True``, and the demand
(the law's value before saturation) is NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Protocol

from autopilot import quaternion as quat

if TYPE_CHECKING:  # numpy is imported by the batch forms only (not by the 76 Hz loop)
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

Vec3 = tuple[float, float, float]
_NAN3: Vec3 = (math.nan, math.nan, math.nan)
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class GainError(ValueError):
    """Gains that break a rule of Theorem 1."""


@dataclass(frozen=True, slots=True)
class Gains:
    """Gains of the bounded law, validated against Theorem 1 on construction.

    Attributes:
        kappa: kappa of eq. (11) (N m); ``0 < kappa <= min(gamma_max_nm) / 2``.
        rho_rad_s: rho_i of eq. (11) (rad/s), ``> 0``.  By Corollary 1 this is the slew-rate
            limit ``|omega_i max|`` of each axis.
        gamma_max_nm: torque bounds Gamma_bar_i of eq. (10) (N m), ``> 0``.

    """

    kappa: float
    rho_rad_s: Vec3
    gamma_max_nm: Vec3

    def __post_init__(self) -> None:
        """Check Theorem 1's rules; raise :class:`GainError` naming the one broken."""
        rho = tuple(float(r) for r in self.rho_rad_s)
        gmax = tuple(float(g) for g in self.gamma_max_nm)
        if len(rho) != 3 or len(gmax) != 3:
            raise GainError("rho and gamma_max need one value per axis (3 each)")
        object.__setattr__(self, "rho_rad_s", rho)
        object.__setattr__(self, "gamma_max_nm", gmax)
        object.__setattr__(self, "kappa", float(self.kappa))
        values = (self.kappa, *rho, *gmax)
        if not all(math.isfinite(v) for v in values):
            raise GainError(f"gains must be finite numbers, got kappa={self.kappa}, "
                            f"rho={rho}, gamma_max={gmax}")
        if min(gmax) <= 0.0:
            raise GainError(f"Theorem 1 needs every torque bound gamma_max_i > 0, got {gmax}")
        if min(rho) <= 0.0:
            raise GainError(f"Theorem 1 needs every rho_i > 0, got rho={rho}")
        if not 0.0 < self.kappa <= min(gmax) / 2.0:
            raise GainError(
                f"Theorem 1 needs 0 < kappa <= min(gamma_max)/2 = {min(gmax) / 2.0:g}, "
                f"got kappa={self.kappa:g}"
            )

    @classmethod
    def paper(cls) -> Gains:
        """The gains of section 5: rho = (4.2, 4.2, 1.74) rad/s, bounds (43), kappa = 0.075."""
        return cls(kappa=0.075, rho_rad_s=(4.2, 4.2, 1.74), gamma_max_nm=(0.40, 0.40, 0.15))

    @classmethod
    def from_slew_limits(
        cls, omega_max_rad_s: Sequence[float], gamma_max_nm: Sequence[float],
        kappa: float | None = None,
    ) -> Gains:
        """Gains for slew-rate limits ``|omega_i max|`` (Corollary 1: ``rho_i = |omega_i max|``).

        ``kappa`` defaults to the largest value Theorem 1 allows, ``min(gamma_max) / 2``.
        """
        gmax = tuple(float(g) for g in gamma_max_nm)
        k = min(gmax) / 2.0 if kappa is None else kappa
        return cls(kappa=k, rho_rad_s=tuple(abs(float(w)) for w in omega_max_rad_s),
                   gamma_max_nm=gmax)  # type: ignore[arg-type]


class LawOutput(NamedTuple):
    """One evaluation of a law.

    ``gamma_nm`` is the torque command (N m, body FRD), ``demand_nm`` the law's value before
    saturation, ``fault`` True when the input was not finite (then ``gamma_nm`` is zero).
    """

    gamma_nm: Vec3
    demand_nm: Vec3
    fault: bool


class BatchLawOutput(NamedTuple):
    """Batch evaluation: ``gamma_nm`` and ``demand_nm`` ``(N, 3)``, ``fault`` ``(N,)`` bool."""

    gamma_nm: NDArray[np.float64]
    demand_nm: NDArray[np.float64]
    fault: NDArray[np.bool_]


class AttitudeLaw(Protocol):
    """What the autopilot and the simulators need of an attitude law."""

    gains: Gains
    sign_selection: bool

    def torque(
        self, q: Sequence[float], omega_rad_s: Sequence[float],
        q_d: Sequence[float] = quat.IDENTITY,
    ) -> LawOutput:
        """Torque for one attitude ``q``, body rates and reference ``q_d`` (plain floats)."""
        ...

    def torque_batch(
        self, q: ArrayLike, omega_rad_s: ArrayLike, q_d: ArrayLike = quat.IDENTITY
    ) -> BatchLawOutput:
        """Torque for ``(N, 4)`` attitudes, ``(N, 3)`` rates, ``(4,)`` or ``(N, 4)`` references."""
        ...


class _QuaternionPD:
    """Shared arithmetic of (11)/(26)/(28) and (31); subclasses choose the saturation."""

    saturate: bool = True

    def __init__(self, gains: Gains, *, sign_selection: bool = True) -> None:
        self.gains = gains
        self.sign_selection = sign_selection
        k = gains.kappa
        r1, r2, r3 = gains.rho_rad_s
        self._k = k
        self._kor = (k / r1, k / r2, k / r3)
        self._gmax = gains.gamma_max_nm

    def torque(
        self, q: Sequence[float], omega_rad_s: Sequence[float],
        q_d: Sequence[float] = quat.IDENTITY,
    ) -> LawOutput:
        """Scalar form (plain floats); see the module docstring for the equations."""
        isfinite = math.isfinite
        q0, q1, q2, q3 = q
        w1, w2, w3 = omega_rad_s
        if q_d is not quat.IDENTITY:
            d0, d1, d2, d3 = q_d
            if not (isfinite(d0) and isfinite(d1) and isfinite(d2) and isfinite(d3)):
                return LawOutput(_ZERO3, _NAN3, True)
            q0, q1, q2, q3 = (
                d0 * q0 + d1 * q1 + d2 * q2 + d3 * q3,
                d0 * q1 - d1 * q0 - d2 * q3 + d3 * q2,
                d0 * q2 + d1 * q3 - d2 * q0 - d3 * q1,
                d0 * q3 - d1 * q2 + d2 * q1 - d3 * q0,
            )
        if not (isfinite(q0) and isfinite(q1) and isfinite(q2) and isfinite(q3)
                and isfinite(w1) and isfinite(w2) and isfinite(w3)):
            return LawOutput(_ZERO3, _NAN3, True)
        k = self._k
        if self.sign_selection and q0 < 0.0:
            k = -k
        kor1, kor2, kor3 = self._kor
        u1 = -(kor1 * w1 + k * q1)
        u2 = -(kor2 * w2 + k * q2)
        u3 = -(kor3 * w3 + k * q3)
        if not self.saturate:
            demand = (u1, u2, u3)
            return LawOutput(demand, demand, False)
        g1, g2, g3 = self._gmax
        return LawOutput(
            (
                g1 if u1 > g1 else (-g1 if u1 < -g1 else u1),
                g2 if u2 > g2 else (-g2 if u2 < -g2 else u2),
                g3 if u3 > g3 else (-g3 if u3 < -g3 else u3),
            ),
            (u1, u2, u3),
            False,
        )

    def torque_batch(
        self, q: ArrayLike, omega_rad_s: ArrayLike, q_d: ArrayLike = quat.IDENTITY
    ) -> BatchLawOutput:
        """Batch form on numpy arrays; identical arithmetic to :meth:`torque`."""
        import numpy as np

        q = np.atleast_2d(np.asarray(q, dtype=float))
        w = np.atleast_2d(np.asarray(omega_rad_s, dtype=float))
        q_d_arr = np.asarray(q_d, dtype=float)
        fault = ~(np.isfinite(q).all(axis=1) & np.isfinite(w).all(axis=1))
        if q_d is not quat.IDENTITY:
            fault |= ~np.isfinite(np.broadcast_to(q_d_arr, q.shape)).all(axis=1)
            with np.errstate(over="ignore", invalid="ignore"):
                q = quat.error_batch(q, q_d_arr)
            fault |= ~np.isfinite(q).all(axis=1)  # the product of finite inputs may overflow
        k = np.full(q.shape[0], self._k)
        if self.sign_selection:
            k = np.where(q[:, 0] < 0.0, -k, k)
        demand = -(np.array(self._kor) * w + k[:, None] * q[:, 1:4])
        gmax = np.array(self._gmax)
        gamma = np.clip(demand, -gmax, gmax) if self.saturate else demand
        if fault.any():
            demand = np.where(fault[:, None], np.nan, demand)
            gamma = np.where(fault[:, None], 0.0, gamma)
        return BatchLawOutput(gamma, demand, fault)


class BoundedLaw(_QuaternionPD):
    """The bounded law: (26)/(28)/(44) with ``sign_selection=True`` (default), else (11)."""

    saturate = True


class UnboundedLaw(_QuaternionPD):
    """The unconstrained law (31), the comparison controller; its torque is not bounded."""

    saturate = False


def lyapunov_w(
    q_e: Sequence[float] | NDArray[np.float64],
    omega_rad_s: Sequence[float] | NDArray[np.float64],
    inertia_kg_m2: ArrayLike,
    kappa: float,
    *,
    sign_selection: bool = True,
) -> float | NDArray[np.float64]:
    """Lyapunov function W of eq. (16), or of eq. (27) with sign selection (J).

    ``W = 1/2 omega^T J omega + 2 kappa (1 - q0)`` (16), with ``|q0|`` in place of ``q0``
    for (27).  Accepts one state or ``(N, 4)``/``(N, 3)`` arrays.
    """
    import numpy as np

    q0 = np.asarray(q_e, dtype=float)[..., 0]
    w = np.asarray(omega_rad_s, dtype=float)
    j = np.asarray(inertia_kg_m2, dtype=float)
    kinetic = 0.5 * np.einsum("...i,ij,...j->...", w, j, w)
    potential = 2.0 * kappa * (1.0 - (np.abs(q0) if sign_selection else q0))
    value = kinetic + potential
    return float(value) if np.ndim(value) == 0 else value


def lyapunov_w_scalar(
    q_e: Sequence[float], omega_rad_s: Sequence[float], inertia_kg_m2: Sequence[Sequence[float]],
    kappa: float, *, sign_selection: bool = True,
) -> float:
    """:func:`lyapunov_w` for one state on plain floats (the 76 Hz loop)."""
    w1, w2, w3 = omega_rad_s
    (j11, j12, j13), (j21, j22, j23), (j31, j32, j33) = inertia_kg_m2
    kinetic = 0.5 * (w1 * (j11 * w1 + j12 * w2 + j13 * w3) + w2 * (j21 * w1 + j22 * w2 + j23 * w3)
                     + w3 * (j31 * w1 + j32 * w2 + j33 * w3))
    q0 = abs(q_e[0]) if sign_selection else q_e[0]
    return kinetic + 2.0 * kappa * (1.0 - q0)


def make_law(name: str, gains: Gains, *, sign_selection: bool = True) -> AttitudeLaw:
    """Law by name: ``bounded`` (the paper's) or ``unbounded`` (eq. (31))."""
    laws: dict[str, type[_QuaternionPD]] = {"bounded": BoundedLaw, "unbounded": UnboundedLaw}
    if name not in laws:
        raise ValueError(f"unknown law {name!r}; choose one of {sorted(laws)}")
    return laws[name](gains, sign_selection=sign_selection)
