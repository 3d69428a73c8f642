"""The parameter table: each parameter's name, type, default, unit, range and meaning.

PX4's names where PX4 has the parameter (``MPC_THR_HOVER``, ``COM_OF_LOSS_T``,
``MAV_SYS_ID``, ``SYS_AUTOSTART``); ``ATT_*`` for the law's gains (see
:mod:`autopilot.gain_params`) and ``SIM_TWIST_*`` for the simulator disturbance.  The
rules that use the table are :class:`autopilot.params.ParamStore`'s.

Every range has a physical reason (``ParamDef.reason``).  The bounds that depend on the
airframe come from :class:`airframe.capability.Capability` (the deliverable torque, the
maximum thrust, the gyro range); without one (a store built for tests or tools) the wide
generic bounds :data:`GENERIC_TORQUE_NM` and :data:`GENERIC_RATE_RAD_S` stand in.  Rules
across parameters (Theorem 1 and the floor of ``ATT_KAPPA``) are in
:mod:`autopilot.params`.
"""

from __future__ import annotations

from dataclasses import dataclass

from airframe.capability import DISTURBANCE_MULTIPLE, MAX_DISTURBANCE_S, Capability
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
        reason: the physical reason for ``[min, max]``.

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
    reason: str = ""

    def __post_init__(self) -> None:
        """Check the name and the type."""
        if not 0 < len(self.name) <= PARAM_ID_LEN or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        object.__setattr__(self, "type", ParamType(self.type))


PX4_GENERIC_QUADROTOR = 4001

RHO_MIN_RAD_S = 0.1
"""Floor of ``ATT_RHO_*`` (rad/s): ten times the 3DM-G's rate noise (0.6 deg/s = 0.0105
rad/s, 1-sigma).  With rho_i near the noise the rate term kappa omega_i / rho_i is noise
at the size of kappa (torque chatter at the bound), and the vehicle may not turn faster
than rho_i (Corollary 1): 90 deg would take 16 s."""
GMAX_MIN_FRACTION = 0.01
"""Floor of ``ATT_GMAX_*`` as a fraction of the airframe's deliverable torque: 1 % is
about the torque of a 1 % rotor-speed mismatch at hover (5 mN m in roll for the paper's
vehicle); a smaller bound could not even hold a trimmed vehicle level."""
GENERIC_TORQUE_NM = 10.0
"""Torque bound (N m) of ``ATT_GMAX_*`` and ``SIM_TWIST_*`` when no airframe is given."""
GENERIC_RATE_RAD_S = 50.0
"""Ceiling (rad/s) of ``ATT_RHO_*`` when no airframe is given."""


def default_params(
    *, hover_thrust: float, gains: Gains | None = None, sign_selection: bool = True,
    system_id: int = 1, capability: Capability | None = None,
) -> tuple[ParamDef, ...]:
    """The parameter table in index order, with the defaults that depend on the vehicle.

    Args:
        hover_thrust: normalised thrust that holds the vehicle's weight (0..1), the
            default of ``MPC_THR_HOVER``.
        gains: default gains of the law (``Gains.paper()`` when None).
        sign_selection: default of ``ATT_SIGN_SEL`` (True: law (26)/(28); False: eq. (11)).
        system_id: default of ``MAV_SYS_ID``.
        capability: the airframe's capability, for the bounds of ``ATT_RHO_*``,
            ``ATT_GMAX_*`` and ``SIM_TWIST_*`` (generic wide bounds when None).

    """
    g = Gains.paper() if gains is None else gains
    r, m = g.rho_rad_s, g.gamma_max_nm
    real, i32 = ParamType.REAL32, ParamType.INT32
    if capability is None:
        torque = (GENERIC_TORQUE_NM,) * 3
        gmax_lo: tuple[float, ...] = (0.0,) * 3
        twist = torque
        rho_hi = (GENERIC_RATE_RAD_S,) * 3
        src = "no airframe given: generic bound"
    else:
        torque = capability.torque_nm
        gmax_lo = tuple(GMAX_MIN_FRACTION * t for t in torque)
        twist = capability.disturbance_torque_nm
        rho_hi = capability.rate_range_rad_s
        src = "the airframe"
    gmax_reason = (f"at least {GMAX_MIN_FRACTION:.0%} of the deliverable torque (a 1 % "
                   "rotor-speed mismatch at hover), at most the torque the rotors deliver at "
                   f"full speed, eq. (43) ({src}): a larger bound is clipped by the mixer")
    rho_reason = (f"at least {RHO_MIN_RAD_S} rad/s (ten times the AHRS rate noise), at most "
                  f"the gyro range omega_bar_i ({src}): Corollary 2 needs rho_i < omega_bar_i")
    twist_reason = (f"at most {DISTURBANCE_MULTIPLE:g} x the deliverable torque of the axis "
                    f"({src}): enough to show saturation, beyond it no physical test")
    axes = ("X", "Y", "Z")
    names = ("roll", "pitch", "yaw")
    return (
        ParamDef("ATT_KAPPA", real, g.kappa,
                 "kappa of eq. (11); Theorem 1: 0 < kappa <= min(ATT_GMAX_*)/2", "N m",
                 0.0, min(torque) / 2.0,
                 reason="Theorem 1's maximum min(ATT_GMAX_*)/2; at least 1 % of it "
                        "(autopilot.params.KAPPA_MIN_FRACTION): below, the law is off"),
        *(ParamDef(f"ATT_RHO_{a}", real, r[i], f"rho_{i + 1} of eq. (11): {n} slew-rate "
                   "limit (Corollary 1)", "rad/s", RHO_MIN_RAD_S, rho_hi[i],
                   reason=rho_reason)
          for i, (a, n) in enumerate(zip(axes, names, strict=True))),
        *(ParamDef(f"ATT_GMAX_{a}", real, m[i], f"{n} torque bound Gamma_bar_{i + 1}, "
                   "eq. (43)", "N m", gmax_lo[i], torque[i], reason=gmax_reason)
          for i, (a, n) in enumerate(zip(axes, names, strict=True))),
        ParamDef("ATT_SIGN_SEL", i32, 1 if sign_selection else 0,
                 "1: sign-selecting law (26)/(28), shorter rotation; 0: eq. (11)", "", 0, 1,
                 reason="a choice between two laws"),
        ParamDef("COM_OF_LOSS_T", real, 0.5,
                 "offboard setpoint loss timeout: OFFBOARD falls back to STABILIZED", "s",
                 0.01, 60.0,
                 reason="PX4's range: from about one control period to a minute"),
        ParamDef("COM_LS_GCS_T", real, 5.0,
                 "lockstep gate timeout: a joined ground station that does not answer a "
                 "step (BA_LOCKSTEP) within this wall time is dropped", "s", 0.1, 60.0,
                 reason="wall time, the only wait of the lockstep gate: from a few steps of a "
                        "busy machine to a minute (autopilot.services.lockstep_gate)"),
        ParamDef("MPC_THR_HOVER", real, hover_thrust,
                 "hover thrust, normalised (0..1 of the maximum)", "", 0.0, 1.0,
                 reason="a fraction of the maximum thrust"),
        *vertical_params(),
        *manual_params(),
        ParamDef("MAV_SYS_ID", i32, system_id, "MAVLink system id (takes effect at restart)",
                 "", 1, 250, reboot_required=True,
                 reason="MAVLink: 0 is broadcast, 251..255 are ground stations'"),
        ParamDef("SYS_AUTOSTART", i32, PX4_GENERIC_QUADROTOR,
                 "airframe id: PX4's generic quadrotor (read-only)", "", 0, 9_999_999,
                 read_only=True, reason="PX4's airframe ids"),
        *(ParamDef(f"SIM_TWIST_{a}", real, 0.0, f"simulator disturbance torque, body "
                   f"{a.lower()} (FRD)", "N m", -twist[i], twist[i], reason=twist_reason)
          for i, a in enumerate(axes)),
        ParamDef("SIM_TWIST_TIME", i32, 0, "duration of the SIM_TWIST_* torque (0: none)",
                 "ms", 0, round(MAX_DISTURBANCE_S * 1000.0),
                 reason="at most airframe.capability.MAX_DISTURBANCE_S, longer than a small "
                        "quadrotor's endurance"),
        ParamDef("SYS_FAILURE_EN", i32, 0, "failure injection (MAV_CMD_INJECT_FAILURE, "
                 "carried out by the simulator): 1 enabled", "", 0, 1,
                 reason="PX4's parameter: a switch, off by default "
                        "(autopilot.services.failure_injection)"),
    )


def manual_params() -> tuple[ParamDef, ...]:
    """The stick input's parameters, PX4's names and defaults.

    Used by :mod:`autopilot.manual` and :mod:`autopilot.services.manual_control`.

    PX4 leaves ``RC_MAP_*`` unassigned (0) until the RC is calibrated; here they default to
    the channels 1..4 (roll, pitch, throttle, yaw) that MAVProxy's ``rc`` and most
    transmitters (AETR) use.
    """
    real, i32 = ParamType.REAL32, ParamType.INT32
    rc_reason = ("RC_CHANNELS_OVERRIDE carries channels 1..18; every stick needs a channel "
                 "(PX4's 0, unassigned, would leave the stick without input)")
    return (
        *(ParamDef(f"RC_MAP_{n.upper()}", i32, i + 1, f"RC channel of the {n} stick "
                   "(RC_CHANNELS_OVERRIDE)", "", 1, 18, reason=rc_reason)
          for i, n in enumerate(("roll", "pitch", "throttle", "yaw"))),
        ParamDef("MPC_MAN_TILT_MAX", real, 35.0, "maximum tilt of the roll and pitch sticks "
                 "(STABILIZED, ALTCTL)", "deg", 1.0, 40.0,
                 reason="PX4's default and minimum; at most 40 deg, the tilt from which the "
                        "paper saw the law stabilise the quadrotor (Remark 4), and where "
                        "holding height takes 1/cos(40 deg) = 1.3 x the hover thrust"),
        ParamDef("MPC_MAN_Y_MAX", real, 150.0, "yaw rate of the full yaw stick "
                 "(STABILIZED, ALTCTL)", "deg/s", 0.0, 400.0,
                 reason="PX4's default and range; the stick's rate is further limited "
                        "to 0.9 x ATT_RHO_Z (autopilot.manual.YAW_RATE_MARGIN), as the law "
                        "turns no faster than rho_3 (Corollary 1)"),
        ParamDef("COM_RC_LOSS_T", real, 0.5, "stick input loss timeout (MANUAL_CONTROL, "
                 "RC_CHANNELS_OVERRIDE)", "s", 0.05, 35.0,
                 reason="PX4's default and maximum; at least 4 control periods at 76 Hz, so "
                        "that one late message is not a loss"),
    )


def vertical_params() -> tuple[ParamDef, ...]:
    """The vertical controller's parameters (:mod:`autopilot.vertical`), PX4's names.

    Defaults are PX4's (``mc_pos_control``) where they suit the paper's vehicle: thrust to
    weight 1.7 (hover at 0.58 of the maximum thrust), the 76 Hz loop, a baro whose height
    noise is a few decimetres; each ``reason`` says why the value and the range hold here.
    """
    real = ParamType.REAL32
    return (
        ParamDef("MPC_Z_P", real, 1.0, "height error to climb-rate setpoint gain", "1/s",
                 0.1, 1.5, reason="PX4's default and range: 1 /s is a 1 s height time "
                 "constant, five times slower than the climb-rate loop (4 /s), so the "
                 "cascade does not overshoot; beyond 1.5 the baro noise (0.3 m) alone "
                 "would command 0.5 m/s"),
        ParamDef("MPC_Z_VEL_P_ACC", real, 4.0, "climb-rate error to acceleration gain",
                 "1/s", 2.0, 15.0, reason="PX4's default and range: a 0.25 s climb-rate "
                 "time constant, 19 control periods at 76 Hz; the thrust margin of a thrust "
                 "to weight of 1.7 (+7 m/s^2, -8 m/s^2) saturates only on errors above "
                 "1.7 m/s, and the 0.1 m/s climb-estimate noise makes 0.4 m/s^2 (0.024 of "
                 "thrust) of jitter"),
        ParamDef("MPC_Z_VEL_I_ACC", real, 2.0, "climb-rate error integral gain", "1/s^2",
                 0.2, 3.0, reason="PX4's default and range: learns a hover-thrust error "
                 "in about 2 s (I / P = 0.5 /s), below the climb loop's 4 /s so the PI "
                 "zero does not cause overshoot; anti-windup stops it while saturated"),
        ParamDef("MPC_Z_VEL_D_ACC", real, 0.0, "climb-rate derivative gain", "s",
                 0.0, 2.0, reason="PX4's default and range: 0, as the climb rate comes "
                 "from a baro (its derivative is noise); the motor lag (30 ms) needs no "
                 "lead at a 0.25 s loop"),
        ParamDef("MPC_Z_VEL_MAX_UP", real, 3.0, "maximum climb rate (full stick up)",
                 "m/s", 0.5, 8.0, reason="PX4's default and range; 3 m/s needs 12 m/s^2 "
                 "for 0.25 s to reach, which the 7 m/s^2 margin gives in 0.5 s"),
        ParamDef("MPC_Z_VEL_MAX_DN", real, 1.5, "maximum descent rate (full stick down)",
                 "m/s", 0.5, 4.0, reason="PX4's default and range: faster descents enter "
                 "the rotors' own downwash (vortex ring state)"),
        ParamDef("MPC_THR_MIN", real, 0.12, "minimum collective thrust of the vertical "
                 "controller", "", 0.05, 0.5, reason="PX4's default and range: below 5 % "
                 "the rotors are too slow for the law's torque (d b s^2 falls with s^2)"),
        ParamDef("MPC_THR_MAX", real, 1.0, "maximum collective thrust of the vertical "
                 "controller", "", 0.0, 1.0, reason="a fraction of the maximum thrust "
                 "(PX4's range); below MPC_THR_HOVER the vehicle cannot climb"),
        ParamDef("MPC_HOLD_DZ", real, 0.1, "throttle-stick deadzone around centre "
                 "(height hold)", "", 0.0, 1.0, reason="PX4's default and range: a "
                 "fraction of the stick half-travel"),
        ParamDef("MPC_LAND_SPEED", real, 0.7, "descent rate of a landing (stick-loss "
                 "failsafe)", "m/s", 0.6, 4.0, reason="PX4's default and minimum: a "
                 "touchdown below 1 m/s does not harm the airframe; at most "
                 "MPC_Z_VEL_MAX_DN's maximum"),
    )
