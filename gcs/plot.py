"""``gcs plot LOG.tlog -o OUT.png``: the paper's figures from a flight log.

Panels (:func:`sitl.figures.plot_run`, each scaled to its data, bounds drawn when in view):
angles (ZYX Euler, deg, yaw unwrapped) with the reference (ATTITUDE_TARGET, dotted), the
settle band and the settle time, body rates with the slew-rate limits ``+-rho_i`` (ATT_RHO_*),
the law's torque with its bounds ``+-Gamma_bar_i`` (ATT_GMAX_*), and the motor commands;
disturbance intervals shaded.  Sources, in order of preference:

- attitude and rates: the simulator's ground truth (HIL_STATE_QUATERNION) when the log has
  it, else the AHRS samples (ATTITUDE_QUATERNION, the simulator's first);
- torque: BA_CONTROLLER_STATUS ``gamma_nm``;
- motors: HIL_ACTUATOR_CONTROLS ``controls[0:4]`` (the autopilot's log), else
  ACTUATOR_OUTPUT_STATUS (a ground station's);
- bounds and gains: the last PARAM_VALUE of ATT_GMAX_*, ATT_RHO_* and ATT_KAPPA (the
  paper's gains if absent);
- disturbances: BA_DISTURBANCE (start ``start_time_usec`` of simulated time, or the
  record's time when 0; with ``time_base`` RELEASE, ``start_time_usec`` after the release
  the simulator's ``sim: released at t=...`` texts give: the last one before the message
  unless a ``sim: reset`` came between, else the next one unless a reset cleared it first)
  and COMMAND_LONG MAV_CMD_BA_DISTURBANCE (now,
  ``param7`` s) not refused by their COMMAND_ACK; overlapping intervals (a message and its
  forwarded copy) are merged.

Every series is sampled at the control steps (BA_CONTROLLER_STATUS) by zero-order hold.
Simulated times are mapped to log time through HIL_STATE_QUATERNION ``time_usec`` when the
log's clock is another one (a ground station's wall clock).  ``--per-panel`` writes
``OUT-angles.png``, ``OUT-rates.png``, ``OUT-torques.png`` and ``OUT-motors.png``.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from autopilot import quaternion as quat
from autopilot.law import Gains
from gcs.replay import load_records
from gcs.shell import ToolError
from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fields import text_of
from mavlink_dialect.params_wire import param_name, param_value
from mavlink_dialect.tlog import TlogRecord
from sitl.figures import plot_run
from sitl.hil_messages import RELEASED, RESET_TEXT
from sitl.metrics import SETTLE_BAND_DEG, settle_time_s

Array = NDArray[np.float64]
PANELS = ("angles", "rates", "torques", "motors")
PLOT_TYPES = ("HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION", "BA_CONTROLLER_STATUS",
              "ATTITUDE_TARGET", "HIL_ACTUATOR_CONTROLS", "ACTUATOR_OUTPUT_STATUS",
              "PARAM_VALUE", "BA_DISTURBANCE", "COMMAND_LONG", "COMMAND_ACK", "STATUSTEXT")
_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


@dataclass
class LogSeries:
    """What the figure draws, sampled at ``t_s``."""

    t_s: Array  # (N,) s from the first sample
    euler_deg: Array  # (N, 3)
    euler_ref_deg: Array  # (N, 3)
    rates_rad_s: Array  # (N, 3)
    torque_nm: Array  # (N, 3)
    motors: Array | None  # (N, 4) or None
    gamma_max_nm: tuple[float, float, float]
    rho_rad_s: tuple[float, float, float]
    disturbances: list[tuple[float, float]]  # (start, end) s
    attitude_source: str
    bounds_from_log: bool
    kappa_nm: float | None = None

    def settle_time_s(self) -> float | None:
        """When the Euler error entered the settle band for good (as ``settle_time_euler_s``).

        None without a reference, or when the error never stays in the band.
        """
        err = (self.euler_deg - self.euler_ref_deg + 180.0) % 360.0 - 180.0
        known = np.isfinite(err).all(axis=1)
        if not known.any():
            return None
        return settle_time_s(self.t_s[known], np.abs(err[known]).max(axis=1) > SETTLE_BAND_DEG)


ByType = dict[str, list[TlogRecord]]


def _by_type(records: Sequence[TlogRecord]) -> ByType:
    out: ByType = {}
    for r in records:
        out.setdefault(r.msg.get_type(), []).append(r)
    return out


def _main_component(records: Sequence[TlogRecord]) -> int | None:
    """The component that sent most of ``records``, the simulator's (25) on a tie."""
    counts = Counter(r.msg.get_srcComponent() for r in records)
    if not counts:
        return None
    return max(counts, key=lambda c: (counts[c], c == SIM_COMPONENT_ID))


def _series(by_type: ByType, kind: str, values: Any) -> tuple[Array, Array]:
    """Times (us) and values of ``kind`` from its main sender (duplicates kept once)."""
    records = by_type.get(kind, [])
    comp = _main_component(records)
    t: list[int] = []
    v: list[Any] = []
    last: Any = None
    for r in records:
        m = r.msg
        if m.get_srcComponent() != comp:
            continue
        row = values(m)
        key = (r.t_us, tuple(row))
        if key == last:  # the same message logged twice (step and stream)
            continue
        last = key
        t.append(r.t_us)
        v.append(row)
    return np.asarray(t, dtype=float), np.asarray(v, dtype=float)


def _hold(t_src: Array, v_src: Array, t: Array, width: int) -> Array:
    """Zero-order hold of ``v_src`` at times ``t`` (NaN before the first sample)."""
    if len(t_src) == 0:
        return np.full((len(t), width), np.nan)
    order = np.argsort(t_src, kind="stable")
    t_src, v_src = t_src[order], v_src[order]
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = v_src[np.clip(idx, 0, None)].astype(float)
    out[idx < 0] = np.nan
    return out


def _params(by_type: ByType) -> dict[str, float]:
    out: dict[str, float] = {}
    for r in by_type.get("PARAM_VALUE", []):
        out[param_name(r.msg)] = float(param_value(r.msg))
    return out


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for start, end in sorted(intervals):
        if out and start <= out[-1][1] + 1e-3:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out


def _disturbances(by_type: ByType) -> list[tuple[float, float]]:
    """Disturbance intervals in log time (us), before merging."""
    truth = by_type.get("HIL_STATE_QUATERNION", [])
    comp = _main_component(truth)
    sim_to_log = [(int(r.msg.time_usec), r.t_us) for r in truth
                  if r.msg.get_srcComponent() == comp]
    sim_t = np.asarray([s for s, _ in sim_to_log], dtype=float)
    offset = np.asarray([t - s for s, t in sim_to_log], dtype=float)

    def to_log(sim_us: float) -> float:
        if len(sim_t) == 0:
            return sim_us
        i = int(np.clip(np.searchsorted(sim_t, sim_us, side="right") - 1, 0, len(sim_t) - 1))
        return sim_us + offset[i]

    texts = [(r.t_us, text_of(r.msg.text)) for r in by_type.get("STATUSTEXT", [])]
    releases = [(t, float(match.group(1)) * 1e6) for t, text in texts
                if (match := RELEASED.search(text))]  # (log, simulated) us
    resets = [t for t, text in texts if text.startswith(RESET_TEXT.split("{")[0])]

    def release_us(t_us: int) -> float | None:
        """The release a RELEASE-timed disturbance logged at ``t_us`` counts from, if any.

        The last release before it, unless a reset came between (the vehicle is held again);
        else the next release, unless a reset clears it before (None: never applied).
        """
        before = [(log, sim) for log, sim in releases if log < t_us]
        if before and not any(before[-1][0] < t < t_us for t in resets):
            return before[-1][1]
        after = [(log, sim) for log, sim in releases if log >= t_us]
        if after and not any(t_us <= t < after[0][0] for t in resets):
            return after[0][1]
        return None

    refused = {(r.msg.get_srcSystem(), r.msg.command) for r in by_type.get("COMMAND_ACK", [])
               if r.msg.result != _ACCEPTED}
    out: list[tuple[float, float]] = []
    for r in (*by_type.get("BA_DISTURBANCE", []), *by_type.get("COMMAND_LONG", [])):
        m = r.msg
        kind = m.get_type()
        if kind == "BA_DISTURBANCE":
            if getattr(m, "time_base", 0) == mavlink.BA_DISTURBANCE_TIME_BASE_RELEASE:
                released = release_us(r.t_us)
                if released is None:  # never released in this log: never applied
                    continue
                start = to_log(released + m.start_time_usec)
            else:
                start = float(r.t_us) if m.start_time_usec == 0 else to_log(m.start_time_usec)
            end = start + m.duration_s * 1e6
            # a reset after the message clears it, waiting or acting (R3: before its start too)
            end = min([end, *(float(t) for t in resets if r.t_us <= t < end)])
            start = max(start, float(r.t_us))  # a start in the past: what is left of it
            if end > start:
                out.append((start, end))
        elif (kind == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_BA_DISTURBANCE
              and (m.target_system, m.command) not in refused):
            out.append((float(r.t_us), r.t_us + m.param7 * 1e6))
    return out


def log_series(records: Sequence[TlogRecord]) -> LogSeries:
    """The figure's series from a decoded log; ToolError if it has no attitude."""
    by_type = _by_type(records)
    if "HIL_STATE_QUATERNION" in by_type:
        source = "HIL_STATE_QUATERNION (ground truth)"
        t_att, att = _series(by_type, "HIL_STATE_QUATERNION", lambda m: (
            *m.attitude_quaternion, m.rollspeed, m.pitchspeed, m.yawspeed))
    else:
        source = "ATTITUDE_QUATERNION (AHRS)"
        t_att, att = _series(by_type, "ATTITUDE_QUATERNION", lambda m: (
            m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed))
    if len(t_att) == 0:
        raise ToolError("the log has no attitude (HIL_STATE_QUATERNION or "
                        "ATTITUDE_QUATERNION)")
    t_tq, tq = _series(by_type, "BA_CONTROLLER_STATUS", lambda m: tuple(m.gamma_nm))
    t_ref, ref = _series(by_type, "ATTITUDE_TARGET", lambda m: tuple(m.q))
    if "HIL_ACTUATOR_CONTROLS" in by_type:
        t_mot, mot = _series(by_type, "HIL_ACTUATOR_CONTROLS", lambda m: tuple(m.controls[:4]))
    else:
        t_mot, mot = _series(by_type, "ACTUATOR_OUTPUT_STATUS", lambda m: tuple(m.actuator[:4]))
    t_us = t_tq if len(t_tq) else t_att
    t_us = t_us[(t_us >= t_att.min())] if len(t_us) else t_us
    if len(t_us) == 0:
        raise ToolError("the log has no control step after its first attitude sample")
    t0 = t_us[0]
    att_h = _hold(t_att, att, t_us, 7)
    euler = np.degrees(quat.to_euler_zyx(att_h[:, :4]))
    ref_h = _hold(t_ref, ref, t_us, 4)
    euler_ref = np.degrees(quat.to_euler_zyx(ref_h))
    params = _params(by_type)
    paper = Gains.paper()
    gmax = tuple(params.get(f"ATT_GMAX_{a}", paper.gamma_max_nm[i]) for i, a in enumerate("XYZ"))
    rho = tuple(params.get(f"ATT_RHO_{a}", paper.rho_rad_s[i]) for i, a in enumerate("XYZ"))
    intervals = [((s - t0) * 1e-6, (e - t0) * 1e-6) for s, e in _disturbances(by_type)]
    return LogSeries(
        t_s=(t_us - t0) * 1e-6, euler_deg=euler, euler_ref_deg=euler_ref,
        rates_rad_s=att_h[:, 4:7], torque_nm=_hold(t_tq, tq, t_us, 3),
        motors=_hold(t_mot, mot, t_us, 4) if len(t_mot) else None,
        gamma_max_nm=gmax, rho_rad_s=rho,  # type: ignore[arg-type]
        disturbances=_merge(intervals), attitude_source=source,
        bounds_from_log=all(f"ATT_GMAX_{a}" in params for a in "XYZ"),
        kappa_nm=params.get("ATT_KAPPA", paper.kappa))


def figure(series: LogSeries, title: str = "") -> Figure:
    """The paper-style figure of ``series`` (:func:`sitl.figures.plot_run`)."""
    return plot_run(series.t_s, series.euler_deg, series.euler_ref_deg, series.rates_rad_s,
                    series.torque_nm, series.gamma_max_nm, series.rho_rad_s,
                    motor_commands=series.motors,
                    disturbance_intervals=series.disturbances, title=title,
                    kappa_nm=series.kappa_nm, settle_time_s=series.settle_time_s())


def save(fig: Figure, out: str | Path, *, per_panel: bool) -> list[Path]:
    """Write ``out`` (one PNG), or ``OUT-<panel>.png`` per panel; returns the paths."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not per_panel:
        fig.savefig(out, dpi=110)
        return [out]
    stem = out.with_suffix("") if out.suffix.lower() == ".png" else out
    paths = []
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    for ax in fig.axes:
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("Time (s)")
    fig.tight_layout()
    for name, ax in zip(PANELS, fig.axes, strict=False):
        box = ax.get_tightbbox(renderer).transformed(fig.dpi_scale_trans.inverted())
        path = stem.with_name(f"{stem.name}-{name}.png")
        fig.savefig(path, dpi=110, bbox_inches=box.padded(0.05))
        paths.append(path)
    return paths


async def cmd_plot(args: argparse.Namespace) -> int:
    """``plot LOG.tlog -o OUT.png [--per-panel]``."""
    records = load_records(args.log, PLOT_TYPES)
    series = log_series(records)
    if not series.bounds_from_log:
        print("warning: no ATT_GMAX_* in the log: the paper's bounds are drawn",
              file=sys.stderr)
    fig = figure(series, title=f"{Path(args.log).name}: {series.attitude_source}")
    try:
        paths = save(fig, args.output, per_panel=args.per_panel)
    except OSError as exc:
        raise ToolError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
