"""ArduPilot's parameters in this model's terms: one table (`AP_TABLE`) from an ArduPilot name to a
dotted SimParams leaf and its unit, and `sim_settings`, which maps a log's or a profile's PARM set
through it, reporting what it cannot map. The one place an ArduPilot name meets a model leaf
(airframe profiles, flight logs and validation read it). No JAX. Details: docs/models.md,
"flightdata/dataflash.py"."""

from __future__ import annotations

import dataclasses
import math

from swingjax.sim.params import PHYSICS_HZ, SimParams, field_meta, out_of_range, with_values


@dataclasses.dataclass(frozen=True)
class ApParam:
    """One ArduPilot parameter: model leaf = value * scale (units of ArduPilot's parameter docs)."""
    name: str
    dotted: str | None      # SimParams leaf; None = the model does not represent it
    scale: float = 1.0
    unit: str = "-"         # ArduPilot's unit of the value in the log
    # For a roll (or second) parameter that shares one model leaf: the parameter that is used.
    same_as: str | None = None
    # 0 means "disabled / no limit" in ArduPilot, which the model's leaf cannot express.
    zero_off: bool = False
    # For unrepresented parameters: the value the model behaves as (a different log value is
    # noted; None = always noted), and why it is not represented.
    implied: float | None = None
    note: str = ""


_CDEG = math.radians(0.01)   # centidegrees -> rad
_CM = 0.01                   # cm -> m

AP_TABLE = (
    # Attitude controller (AC_AttitudeControl; roll and pitch share one set of gains in the model).
    ApParam("ATC_INPUT_TC", "flight.input_tc_s", 1.0, "s"),
    ApParam("ATC_ANG_PIT_P", "flight.ang_p", 1.0, "1/s"),
    ApParam("ATC_ANG_RLL_P", "flight.ang_p", 1.0, "1/s", same_as="ATC_ANG_PIT_P"),
    ApParam("ATC_ANG_YAW_P", "flight.ang_yaw_p", 1.0, "1/s"),
    ApParam("ATC_ACCEL_P_MAX", "flight.accel_rp_max_rad_s2", _CDEG, "cdeg/s/s", zero_off=True),
    ApParam("ATC_ACCEL_R_MAX", "flight.accel_rp_max_rad_s2", _CDEG, "cdeg/s/s", same_as="ATC_ACCEL_P_MAX",
            zero_off=True),
    ApParam("ATC_ACCEL_Y_MAX", "flight.accel_y_max_rad_s2", _CDEG, "cdeg/s/s", zero_off=True),
    ApParam("ATC_RAT_PIT_P", "flight.rate_rp_p", 1.0, "-"),
    ApParam("ATC_RAT_PIT_I", "flight.rate_rp_i", 1.0, "-"),
    ApParam("ATC_RAT_PIT_D", "flight.rate_rp_d", 1.0, "-"),
    ApParam("ATC_RAT_PIT_IMAX", "flight.rate_rp_imax", 1.0, "-"),
    # One first-order filter stands for the target (FLTT) and the derivative (FLTD) filter.
    ApParam("ATC_RAT_PIT_FLTD", "flight.rate_filt_hz", 1.0, "Hz"),
    ApParam("ATC_RAT_PIT_FLTT", "flight.rate_filt_hz", 1.0, "Hz", same_as="ATC_RAT_PIT_FLTD"),
    ApParam("ATC_RAT_RLL_P", "flight.rate_rp_p", 1.0, "-", same_as="ATC_RAT_PIT_P"),
    ApParam("ATC_RAT_RLL_I", "flight.rate_rp_i", 1.0, "-", same_as="ATC_RAT_PIT_I"),
    ApParam("ATC_RAT_RLL_D", "flight.rate_rp_d", 1.0, "-", same_as="ATC_RAT_PIT_D"),
    ApParam("ATC_RAT_RLL_IMAX", "flight.rate_rp_imax", 1.0, "-", same_as="ATC_RAT_PIT_IMAX"),
    ApParam("ATC_RAT_RLL_FLTD", "flight.rate_filt_hz", 1.0, "Hz", same_as="ATC_RAT_PIT_FLTD"),
    ApParam("ATC_RAT_RLL_FLTT", "flight.rate_filt_hz", 1.0, "Hz", same_as="ATC_RAT_PIT_FLTD"),
    ApParam("ATC_RAT_YAW_P", "flight.rate_yaw_p", 1.0, "-"),
    ApParam("ATC_RAT_YAW_I", "flight.rate_yaw_i", 1.0, "-"),
    ApParam("ATC_RAT_YAW_FLTE", "flight.rate_yaw_filt_hz", 1.0, "Hz"),
    ApParam("ATC_RAT_YAW_FLTT", "flight.rate_filt_hz", 1.0, "Hz", same_as="ATC_RAT_PIT_FLTD"),
    ApParam("ATC_RAT_YAW_IMAX", "flight.rate_rp_imax", 1.0, "-", same_as="ATC_RAT_PIT_IMAX"),
    ApParam("ATC_RAT_YAW_D", None, implied=0.0, note="the model's yaw rate loop is PI"),
    ApParam("ATC_RAT_PIT_FLTE", None, unit="Hz", implied=0.0, note="no rate error filter on roll/pitch in the model"),
    ApParam("ATC_RAT_RLL_FLTE", None, unit="Hz", implied=0.0, note="no rate error filter on roll/pitch in the model"),
    ApParam("ATC_RAT_PIT_FF", None, implied=0.0, note="no rate feed-forward gain in the model"),
    ApParam("ATC_RAT_RLL_FF", None, implied=0.0, note="no rate feed-forward gain in the model"),
    ApParam("ATC_RAT_PIT_SMAX", None, implied=0.0, note="no slew-rate limit in the model"),
    ApParam("ATC_RAT_RLL_SMAX", None, implied=0.0, note="no slew-rate limit in the model"),
    ApParam("ATC_RATE_FF_ENAB", None, implied=1.0, note="the model always feeds the shaped rate forward"),
    ApParam("ATC_RATE_P_MAX", None, unit="deg/s", implied=0.0, note="no body-rate limit in the model"),
    ApParam("ATC_RATE_R_MAX", None, unit="deg/s", implied=0.0, note="no body-rate limit in the model"),
    ApParam("ATC_ANGLE_BOOST", None, implied=1.0, note="the model always applies the angle boost"),
    ApParam("ANGLE_MAX", "flight.angle_max_rad", _CDEG, "cdeg"),
    # Position controller (AC_PosControl; @Units from its parameter docs).
    ApParam("PSC_ANGLE_MAX", None, unit="deg", implied=0.0,
            note="0 = ANGLE_MAX; a non-zero lean limit of the position controller is not modelled"),
    ApParam("PSC_POSXY_P", "flight.pos_p", 1.0, "1/s"),
    ApParam("PSC_VELXY_P", "flight.vel_p", 1.0, "1/s"),
    ApParam("PSC_VELXY_I", "flight.vel_i", 1.0, "1/s^2"),
    ApParam("PSC_VELXY_D", "flight.vel_d", 1.0, "-"),
    ApParam("PSC_VELXY_IMAX", "flight.vel_imax_m_s2", _CM, "cm/s/s"),
    ApParam("PSC_VELXY_FLTE", "flight.vel_filt_e_hz", 1.0, "Hz"),
    ApParam("PSC_VELXY_FLTD", "flight.vel_filt_d_hz", 1.0, "Hz"),
    ApParam("PSC_VELXY_FF", None, implied=0.0, note="no velocity feed-forward gain in the model"),
    ApParam("PSC_JERK_XY", "flight.shape_jerk_xy_m_s3", 1.0, "m/s/s/s"),
    ApParam("WPNAV_ACCEL", "flight.shape_accel_xy_m_s2", _CM, "cm/s/s"),
    ApParam("WPNAV_SPEED", "flight.shape_vel_xy_m_s", _CM, "cm/s"),
    # Every published log hovers in Loiter (MODE 5), where AC_Loiter sets the position P's
    # correction accel (set_correction_speed_accel_NE) to LOIT_ACC_MAX.
    ApParam("LOIT_ACC_MAX", "flight.pos_corr_accel_m_s2", _CM, "cm/s/s"),
    ApParam("LOIT_SPEED", None, unit="cm/s",
            note="LOITER shapes the pilot's sticks with LOIT_*; the model shapes a position target with WPNAV_*"),
    ApParam("PSC_POSZ_P", "flight.posz_p", 1.0, "1/s"),
    ApParam("PSC_VELZ_P", "flight.velz_p", 1.0, "1/s"),
    ApParam("PSC_VELZ_I", None, implied=0.0, note="the model's vertical velocity loop is P only"),
    ApParam("PSC_VELZ_D", None, implied=0.0, note="the model's vertical velocity loop is P only"),
    ApParam("PSC_ACCZ_P", "flight.accz_p", 1.0, "-"),
    ApParam("PSC_ACCZ_I", "flight.accz_i", 1.0, "-"),
    ApParam("PSC_ACCZ_IMAX", "flight.accz_imax", 1.0, "d%"),
    ApParam("PSC_ACCZ_FLTE", "flight.accz_filt_hz", 1.0, "Hz"),
    ApParam("PSC_ACCZ_D", None, implied=0.0, note="the model's vertical accel loop is PI"),
    ApParam("PILOT_ACCEL_Z", None, unit="cm/s/s", implied=250.0, note="fixed at 250 in flight.py"),
    ApParam("PILOT_SPEED_UP", None, unit="cm/s", implied=250.0, note="fixed at 250 in flight.py"),
    ApParam("SCHED_LOOP_RATE", None, unit="Hz", implied=float(PHYSICS_HZ),
            note=f"the model's flight stack runs at {PHYSICS_HZ} Hz"),
    # Motors (AP_MotorsMulticopter).
    ApParam("MOT_THST_EXPO", "flight.thst_expo", 1.0, "-"),
    ApParam("MOT_SPIN_MIN", "flight.spin_min", 1.0, "-"),
    ApParam("MOT_SPIN_MAX", "flight.spin_max", 1.0, "-"),
    ApParam("MOT_THST_HOVER", None,
            note="the model's hover throttle follows from its rotor thrust (airframe.rotor_thrust_max_n), "
                 "taken as learned"),
    ApParam("MOT_HOVER_LEARN", None, implied=2.0,
            note="the model takes the hover throttle as learned; 0 flies the altitude loop's feed-forward "
                 "on MOT_THST_HOVER as set, leaving the rest to PSC_ACCZ_I"),
    # Sensors (AP_InertialSensor).
    ApParam("INS_ACCEL_FILTER", "sensors.accel_filt_hz", 1.0, "Hz"),
    ApParam("INS_GYRO_FILTER", "sensors.gyro_filt_hz", 1.0, "Hz"),
    ApParam("INS_HNTCH_ENABLE", None, implied=0.0, note="no harmonic notch in the model"),
    ApParam("INS_HNTC2_ENABLE", None, implied=0.0, note="no harmonic notch in the model"),
    # The authors' older observer (an RLS on a fixed frequency, KeitaTK/Ardupilot-UmemotoLab, 2025),
    # not the paper's EKF that this model runs: reported, not mapped.
    ApParam("OBS_CORR_GAIN", None, note="gain of the authors' older RLS observer, not the EKF damper's k_c"),
    ApParam("OBS_DIST_FREQ", None, unit="Hz",
            note="the older RLS observer's fixed frequency; the EKF estimates it (observer.w_init_rad_s is its start)"),
    ApParam("OBS_RLS_LAMBDA", None, note="forgetting factor of the older RLS observer; no EKF counterpart"),
    ApParam("OBS_RLS_COV_INIT", None, note="initial covariance of the older RLS observer; no EKF counterpart"),
    ApParam("OBS_FILT_CUTOFF", None, unit="Hz", note="input filter of the older RLS observer; no EKF counterpart"),
    ApParam("OBS_PRED_TIME", None, unit="s", note="look-ahead of the older RLS observer (the EKF's is damper.pred_time_s)"),
)
AP_PARAMS = {p.name: p for p in AP_TABLE}
# Prefixes whose unlisted parameters are named in the notes (the flight-control families);
# the rest (calibration, I/O, failsafes, logging, ...) are counted in one line.
NAMED_PREFIXES = ("ATC_", "PSC_", "MOT_", "OBS_", "WPNAV_", "LOIT_")


def to_model(p: ApParam, value: float) -> float:
    """An ArduPilot value in the model's unit. Centidegrees go through degrees, so ArduPilot's
    defaults land on the model's defaults exactly (110000 cdeg/s/s -> radians(1100.0))."""
    if p.scale == _CDEG:
        return math.radians(value / 100.0)
    return value * p.scale


def sim_settings(params: dict, where: str) -> tuple[dict, list]:
    """A log's PARM set -> ({dotted SimParams name: value}, notes).

    Every mapped value is converted to the model's unit and checked against the leaf's range;
    one note line (name, value, why) per value that is out of range, unknown to the model, a roll
    gain that differs from the pitch gain the model uses, or an unrepresented parameter whose
    value differs from what the model assumes. The settings pass `params.with_values`.
    """
    settings, notes, by_leaf = {}, [], {}
    for p in AP_TABLE:
        if p.name not in params:
            continue
        v = float(params[p.name])
        shown = f"{p.name} = {v:g}" + ("" if p.unit == "-" else f" {p.unit}")
        if p.dotted is None:
            if p.implied is None or v != p.implied:
                assumes = "" if p.implied is None else f" (the model behaves as {p.implied:g})"
                notes.append(f"{shown}: not represented in the model{assumes}: {p.note}")
            continue
        if p.same_as is not None:
            ref = params.get(p.same_as)
            if ref is not None and float(ref) != v:
                notes.append(f"{shown}: differs from {p.same_as} = {float(ref):g}; the model has one value "
                             f"({p.dotted}) and uses {p.same_as}'s")
            if ref is not None:
                continue
        if p.zero_off and v == 0.0:
            notes.append(f"{shown}: 0 disables the limit in ArduPilot, which {p.dotted} cannot express; "
                         f"kept the model's value")
            continue
        group, _, leaf = p.dotted.partition(".")
        meta = field_meta(group, leaf)
        value = to_model(p, v)
        why = out_of_range(value, meta)
        if why:
            notes.append(f"{shown}: {p.dotted} = {value:g} {meta.get('unit', '')} is {why}; kept the model's value")
            continue
        if p.dotted in by_leaf:  # a second name for a leaf already set (no same_as link): keep the first
            continue
        by_leaf[p.dotted] = p.name
        settings[p.dotted] = value
    # Cross-leaf constraints of params.validate (spin_min < spin_max, w_min < w_max).
    if "flight.spin_min" in settings or "flight.spin_max" in settings:
        d = SimParams().flight
        lo, hi = settings.get("flight.spin_min", d.spin_min), settings.get("flight.spin_max", d.spin_max)
        if lo >= hi:
            notes.append(f"MOT_SPIN_MIN/MAX: spin_min {lo:g} >= spin_max {hi:g}; kept the model's values")
            settings.pop("flight.spin_min", None)
            settings.pop("flight.spin_max", None)
    groups: dict = {}
    others = 0
    for name in sorted(params):
        if name in AP_PARAMS:
            continue
        prefix = next((pre for pre in NAMED_PREFIXES if name.startswith(pre)), None)
        if prefix is None:
            others += 1
        else:
            groups.setdefault(prefix, []).append(name)
    for prefix, names in groups.items():
        notes.append(f"{prefix}*: {len(names)} further parameters have no counterpart in the model: {', '.join(names)}")
    if others:
        notes.append(f"{others} other parameters (calibration, I/O, failsafes, EKF3, logging, ...) have no "
                     f"counterpart in the model and are not listed")
    with_values(SimParams(), settings, where=where)  # the contract: these settings are valid
    return settings, notes
