"""The law's gains as parameters: the one mapping between Gains and the ``ATT_*`` names.

Used by the autopilot's table, the log replay and the command lines.

``ATT_KAPPA`` is kappa, ``ATT_RHO_X/Y/Z`` rho_1..3 (rad/s), ``ATT_GMAX_X/Y/Z`` the torque
bounds Gamma_bar_1..3 (N m), ``ATT_SIGN_SEL`` 1 for the sign-selecting law (26)/(28),
0 for eq. (11).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping, Sequence

from autopilot.law import Gains
from mavlink_dialect.cliargs import finite_float_arg, floats_arg

KAPPA = "ATT_KAPPA"
RHO = ("ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z")
GAMMA_MAX = ("ATT_GMAX_X", "ATT_GMAX_Y", "ATT_GMAX_Z")
SIGN_SEL = "ATT_SIGN_SEL"
ATT_GAIN_NAMES = (KAPPA, *RHO, *GAMMA_MAX)
"""The parameters that make :class:`~autopilot.law.Gains` (Theorem 1 checks them together)."""
LAW_PARAM_NAMES = (*ATT_GAIN_NAMES, SIGN_SEL)
"""Every parameter the law reads: the gains and the sign selection."""


def gains_from(value: Callable[[str], float] | Mapping[str, float]) -> Gains:
    """The gains from parameter values (a mapping or a ``name -> value`` function).

    Raises :class:`~autopilot.law.GainError` when they break Theorem 1.
    """
    v = value.__getitem__ if isinstance(value, Mapping) else value
    return Gains(kappa=v(KAPPA), rho_rad_s=(v(RHO[0]), v(RHO[1]), v(RHO[2])),
                 gamma_max_nm=(v(GAMMA_MAX[0]), v(GAMMA_MAX[1]), v(GAMMA_MAX[2])))


def paper_gains_with(kappa: float | None = None, rho_rad_s: Sequence[float] | None = None,
                     gamma_max_nm: Sequence[float] | None = None) -> Gains:
    """The paper's gains (section 5) with the given overrides (GainError on Theorem 1)."""
    paper = Gains.paper()
    return Gains(kappa=paper.kappa if kappa is None else kappa,
                 rho_rad_s=paper.rho_rad_s if rho_rad_s is None else tuple(rho_rad_s),
                 gamma_max_nm=paper.gamma_max_nm if gamma_max_nm is None
                 else tuple(gamma_max_nm))


def add_gain_options(p: argparse.ArgumentParser) -> None:
    """``--kappa``, ``--rho``, ``--gamma-max``: the paper's gains overridden.

    For :func:`paper_gains_with`; the same options in every command that takes them.
    """
    p.add_argument("--kappa", type=finite_float_arg, help="kappa (N m), Theorem 1")
    p.add_argument("--rho", type=floats_arg(3, "rad/s"), metavar="X,Y,Z",
                   help="rho_i (rad/s) = slew-rate limits (Corollary 1)")
    p.add_argument("--gamma-max", type=floats_arg(3, "N m"), metavar="X,Y,Z",
                   help="torque bounds (N m), eq. (10)")
