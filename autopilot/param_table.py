"""The parameter table: each parameter's name, type, default, unit, range and meaning.

PX4's names where PX4 has the parameter (``MPC_THR_HOVER``, ``COM_OF_LOSS_T``,
``MAV_SYS_ID``, ``SYS_AUTOSTART``); ``ATT_*`` for the law's gains (see
:mod:`autopilot.gain_params`) and ``SIM_TWIST_*`` for the simulator disturbance.  The
rules that use the table are :class:`autopilot.params.ParamStore`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.law import Gains
from mavlink_dialect.params_wire import PARAM_ID_LEN, Number, ParamType


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter of the table.

    Attributes:
        name: MAVLink ``param_id``, 1..16 ASCII characters.
        type: :class:`ParamType`.
        default: default value (in ``unit``).
        description: one line for a GCS or a CLI.
        unit: unit of the value (``""`` when none).
        min: smallest accepted value (inclusive), None for no bound.
        max: largest accepted value (inclusive), None for no bound.
        read_only: only a set to the current value is accepted.
        reboot_required: the new value takes effect at the next start.

    """

    name: str
    type: ParamType
    default: Number
    description: str
    unit: str = ""
    min: Number | None = None
    max: Number | None = None
    read_only: bool = False
    reboot_required: bool = False

    def __post_init__(self) -> None:
        """Check the name and the type."""
        if not 0 < len(self.name) <= PARAM_ID_LEN or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        object.__setattr__(self, "type", ParamType(self.type))


PX4_GENERIC_QUADROTOR = 4001


def default_params(
    *, hover_thrust: float, gains: Gains | None = None, sign_selection: bool = True,
    system_id: int = 1,
) -> tuple[ParamDef, ...]:
    """The parameter table in index order, with the defaults that depend on the vehicle.

    Args:
        hover_thrust: normalised thrust that holds the vehicle's weight (0..1), the
            default of ``MPC_THR_HOVER``.
        gains: default gains of the law (``Gains.paper()`` when None).
        sign_selection: default of ``ATT_SIGN_SEL`` (True: law (26)/(28); False: eq. (11)).
        system_id: default of ``MAV_SYS_ID``.

    """
    g = Gains.paper() if gains is None else gains
    r, m = g.rho_rad_s, g.gamma_max_nm
    real, i32 = ParamType.REAL32, ParamType.INT32
    return (
        ParamDef("ATT_KAPPA", real, g.kappa,
                 "kappa of eq. (11); Theorem 1: 0 < kappa <= min(ATT_GMAX_*)/2", "N m",
                 0.0, 10.0),
        ParamDef("ATT_RHO_X", real, r[0], "rho_1 of eq. (11): roll slew-rate limit "
                 "(Corollary 1)", "rad/s", 0.0, 50.0),
        ParamDef("ATT_RHO_Y", real, r[1], "rho_2 of eq. (11): pitch slew-rate limit "
                 "(Corollary 1)", "rad/s", 0.0, 50.0),
        ParamDef("ATT_RHO_Z", real, r[2], "rho_3 of eq. (11): yaw slew-rate limit "
                 "(Corollary 1)", "rad/s", 0.0, 50.0),
        ParamDef("ATT_GMAX_X", real, m[0], "roll torque bound Gamma_bar_1, eq. (43)", "N m",
                 0.0, 10.0),
        ParamDef("ATT_GMAX_Y", real, m[1], "pitch torque bound Gamma_bar_2, eq. (43)", "N m",
                 0.0, 10.0),
        ParamDef("ATT_GMAX_Z", real, m[2], "yaw torque bound Gamma_bar_3, eq. (43)", "N m",
                 0.0, 10.0),
        ParamDef("ATT_SIGN_SEL", i32, 1 if sign_selection else 0,
                 "1: sign-selecting law (26)/(28), shorter rotation; 0: eq. (11)", "", 0, 1),
        ParamDef("COM_OF_LOSS_T", real, 0.5,
                 "offboard setpoint loss timeout: OFFBOARD falls back to STABILIZED", "s",
                 0.01, 60.0),
        ParamDef("MPC_THR_HOVER", real, hover_thrust,
                 "hover thrust, normalised (0..1 of the maximum)", "", 0.0, 1.0),
        ParamDef("MAV_SYS_ID", i32, system_id, "MAVLink system id (takes effect at restart)",
                 "", 1, 250, reboot_required=True),
        ParamDef("SYS_AUTOSTART", i32, PX4_GENERIC_QUADROTOR,
                 "airframe id: PX4's generic quadrotor (read-only)", "", 0, 9_999_999,
                 read_only=True),
        ParamDef("SIM_TWIST_X", real, 0.0, "simulator disturbance torque, body x (FRD)",
                 "N m", -10.0, 10.0),
        ParamDef("SIM_TWIST_Y", real, 0.0, "simulator disturbance torque, body y (FRD)",
                 "N m", -10.0, 10.0),
        ParamDef("SIM_TWIST_Z", real, 0.0, "simulator disturbance torque, body z (FRD)",
                 "N m", -10.0, 10.0),
        ParamDef("SIM_TWIST_TIME", i32, 0, "duration of the SIM_TWIST_* torque (0: none)",
                 "ms", 0, 3_600_000),
    )
