"""The exported parameters: one row per ArduPilot parameter of the applet (SWNG_*) and the authors'
fork (OBS_*), the one source of their names, indices, units, ranges and defaults.

Each row points at a field of swingjax/sim/params.py (unit, source, default and range come from its
metadata) or, for the settings that exist only on the vehicle (enable, RC switches), carries its
own. `target_values` turns SI values by dotted key into one target's names and float32 values,
refusing what the vehicle would not take. Notes on units, ranges and the fork: docs/engine.md.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from swingjax.sim.params import ParamError, SimParams, field_meta


# Scripting parameter table of the applet: a key (0..200, unique on a vehicle) and a prefix no known
# script uses (docs/engine.md, parameters.py); with the prefix a name has at most 11 characters.
TABLE_KEY = 167
PREFIX = "SWNG_"
TARGETS = ("applet", "obs-fork")
NAME_RE = re.compile(r"^[A-Z][A-Z_0-9]*$")
NAME_MAX = 16  # AP_MAX_NAME_SIZE: ArduPilot parameter names, prefix included
TWO_PI = 2.0 * math.pi
# The hand-written fork's constants (AP_Observer.h, research notes A.1) for the rows it has no
# parameter for.
FORK_MASS_KG = 1.4
FORK_THRUST_SCALE_KG = 6.3157
FORK_THRUST_OFFSET_KG = -0.9995
FORK_P0 = 10.0
SCRIPTING_AUX = {0: "None", **{300 + i: f"Scripting{i + 1}" for i in range(8)}}  # RCx_OPTION 300..307


class ExportError(ParamError):
    """A value cannot be exported, or a parameter file is malformed (names the value and where)."""


@dataclasses.dataclass(frozen=True)
class Exported:
    """One exported parameter. `key` is a dotted params.py name, or "applet.<name>" for the
    settings that exist only on the vehicle (those carry unit, range and default themselves)."""
    key: str
    index: int                 # the applet's param table index: persistent, never reuse one
    name: str                  # applet name without the prefix
    display: str               # @DisplayName
    description: str           # @Description (units are appended when ArduPilot has none)
    user: str = "Standard"
    applet_scale: float = 1.0  # applet value = applet_scale * SI value
    applet_units: str | None = None  # ArduPilot @Units of the applet value (None: none fits)
    fork_name: str | None = None
    fork_scale: float = 1.0
    fork_offset: float = 0.0
    fork_fixed: float | None = None  # the fork hard-codes this SI value instead of a parameter
    fork_note: str = ""              # why the fork has no such parameter, or how its one differs
    lo: float | None = None    # range overrides in SI units (None = params.py's), with a reason
    hi: float | None = None
    fork_lo: float | None = None
    fork_hi: float | None = None
    default: float | None = None  # overrides params.py's default (applet-only rows, NaN defaults)
    values: tuple | None = None   # ((value, label), ...) of an enumeration (@Values)
    unit: str | None = None       # SI unit of applet-only rows
    source: str | None = None     # source of the default when not params.py's

    # --- derived from params.py ----------------------------------------------------------
    def meta(self) -> dict:
        if self.key.startswith("applet."):
            return dict(unit=self.unit, source=self.source, lo=None, hi=None, lo_open=False)
        group, _, name = self.key.partition(".")
        meta = field_meta(group, name)
        return {**meta, "source": self.source or meta.get("source")}

    def default_si(self) -> float:
        if self.default is not None:
            return float(self.default)
        group, _, name = self.key.partition(".")
        return float(getattr(getattr(SimParams(), group), name))

    def range_si(self, target: str = "applet") -> tuple[float, float, bool]:
        """(lo, hi, lo_open) in SI units: the target's documented range."""
        meta = self.meta()
        lo = self.lo if self.lo is not None else meta.get("lo")
        hi = self.hi if self.hi is not None else meta.get("hi")
        lo_open = bool(meta.get("lo_open")) and self.lo is None
        if target == "obs-fork":
            if self.fork_lo is not None:
                lo, lo_open = self.fork_lo, False
            if self.fork_hi is not None:
                hi = self.fork_hi
        if lo is None or hi is None:
            raise AssertionError(f"{self.key}: exported without a documented range")
        return float(lo), float(hi), lo_open

    def full_name(self, target: str) -> str | None:
        return PREFIX + self.name if target == "applet" else self.fork_name

    def to_target(self, value_si: float, target: str) -> float:
        if target == "applet":
            return self.applet_scale * value_si
        return self.fork_offset + self.fork_scale * value_si


_NO_SCHEDULE = "the fork has no gain schedule: OBS_CORR_GAIN is a fixed k_c"


def _freq(key, index, name, display, what, fork):
    return Exported(key, index, name, display,
                    f"{what} Frequencies are in Hz here; the EKF state and the fork's OBS_ "
                    f"parameter are in rad/s.",
                    applet_scale=1.0 / TWO_PI, applet_units="Hz", fork_name=fork)


def _gate(key, index, name, display, what, fork_default, fork=None, note=""):
    """A 0/1 switch of one of the observer's robustness gates (off by default, as params.py)."""
    return Exported(key, index, name, display, what, values=((0, "Off"), (1, "On")),
                    fork_name=fork, fork_note=note,
                    source=f"swingjax: off = the paper's EKF ([fork] {fork_default})")


PARAMETERS: tuple[Exported, ...] = (
    Exported("applet.enable", 1, "ENABLE", "Swing damper enable",
             "0: the script does nothing and clears its offset; 1: it estimates the payload swing "
             "and, when its switch is on and the vehicle flies in a supported mode (Auto, Guided, "
             "Loiter, Brake), injects the correction. With KC = 0 and KC_MODE 0 it only estimates.",
             values=((0, "Disabled"), (1, "Enabled")), default=1.0, unit="flag",
             lo=0.0, hi=1.0,
             fork_note="the fork switches its output with an RC aux switch (RC7_OPTION 47)"),
    Exported("damper.kc", 2, "KC", "Swing damping gain k_c",
             "Correction angle per unit of estimated swing acceleration: roll = KC*F_y/MASS, "
             "pitch = -KC*F_x/MASS. With KC_MODE 1 the gain until a payload is detected.",
             fork_name="OBS_CORR_GAIN", fork_lo=0.0, fork_hi=1.0),
    Exported("damper.theta_max_rad", 3, "ANG_MAX", "Swing correction angle limit",
             "Limit of each correction angle (roll and pitch).", applet_units="rad",
             fork_name="OBS_MAX_CORR_ANG"),
    Exported("damper.pred_time_s", 4, "PRED_T", "Swing force look-ahead time",
             "Force used for the correction: d + PRED_T*d_dot + c (first-order look-ahead).",
             applet_units="s", fork_name="OBS_PRED_TIME", fork_lo=0.0, fork_hi=0.5),
    Exported("observer.q_d", 5, "Q_D", "Swing EKF process noise of d",
             "Per-step variance added to P of the oscillating force d.", user="Advanced",
             fork_name="OBS_EKF_Q_D"),
    Exported("observer.q_dd", 6, "Q_DD", "Swing EKF process noise of d_dot",
             "Per-step variance added to P of the force rate d_dot.", user="Advanced",
             fork_name="OBS_EKF_Q_DD"),
    Exported("observer.q_c", 7, "Q_C", "Swing EKF process noise of c",
             "Per-step variance added to P of the force bias c.", user="Advanced",
             fork_name="OBS_EKF_Q_C"),
    Exported("observer.q_w", 8, "Q_W", "Swing EKF process noise of omega",
             "Per-step variance added to P of the swing angular frequency omega (rad/s)^2. "
             "Larger: faster but noisier frequency estimate.",
             fork_name="OBS_EKF_Q_W"),
    Exported("observer.r_meas", 9, "R_MEAS", "Swing EKF measurement noise",
             "Variance of the measured horizontal disturbance force.", user="Advanced",
             fork_name="OBS_EKF_R_MEAS"),
    _freq("observer.w_init_rad_s", 10, "FRQ_INIT", "Swing frequency initial value",
          "Swing frequency the EKF starts from (and keeps when FRQ_EST = 0); sqrt(g/L)/(2 pi) "
          "for a cable of length L.", "OBS_EKF_W_INIT"),
    _freq("observer.w_min_rad_s", 11, "FRQ_MIN", "Swing frequency lower limit",
          "Lower clamp of the estimated swing frequency (longest cable expected).",
          "OBS_EKF_W_MIN"),
    _freq("observer.w_max_rad_s", 12, "FRQ_MAX", "Swing frequency upper limit",
          "Upper clamp of the estimated swing frequency (shortest cable expected).",
          "OBS_EKF_W_MAX"),
    Exported("observer.inn_max_n", 13, "INN_MAX", "Swing EKF innovation limit",
             "Innovations are clipped to +-INN_MAX before the state update (spike rejection).",
             applet_units="N", fork_name="OBS_EKF_INN_MAX"),
    Exported("observer.p0", 14, "P0", "Swing EKF initial covariance",
             "The EKF starts (and restarts on reset) with P = P0 * I.", user="Advanced",
             fork_fixed=FORK_P0),
    Exported("observer.amp_freeze_n", 15, "AMP_FRZ", "Swing frequency freeze amplitude",
             "Below this estimated swing amplitude sqrt(d^2+(d_dot/omega)^2) the frequency is "
             "not observable and is held.", user="Advanced", applet_units="N",
             fork_note="the fork (fade version) has no amplitude freeze"),
    Exported("observer.freq_online", 16, "FRQ_EST", "Swing frequency estimation",
             "1: the EKF estimates the swing frequency; 0: it is held at FRQ_INIT.",
             values=((0, "Held at FRQ_INIT"), (1, "Estimated")),
             fork_name="OBS_W_FREEZE", fork_scale=-1.0, fork_offset=1.0),
    Exported("damper.fade_th_n", 17, "FADE_TH", "Swing correction fade threshold",
             "The correction of an axis fades out when its estimated amplitude has stayed below "
             "FADE_TH for FADE_DLY.", applet_units="N", fork_name="OBS_FADE_TH"),
    Exported("damper.fade_dly_s", 18, "FADE_DLY", "Swing correction fade delay",
             "Time the amplitude must stay below FADE_TH before the correction fades out.",
             applet_units="s", fork_name="OBS_FADE_DLY"),
    Exported("damper.fade_in_s", 19, "FADE_IN_T", "Swing correction fade-in time constant",
             "Time constant of the first-order fade back in.", applet_units="s",
             fork_name="OBS_FADE_IN_T"),
    Exported("damper.fade_out_s", 20, "FADE_OUT_T", "Swing correction fade-out time constant",
             "Time constant of the first-order fade out.", applet_units="s",
             fork_name="OBS_FADE_OUT_T"),
    Exported("observer.mass_kg", 21, "MASS", "Vehicle mass for the swing force",
             "Vehicle mass (without payload): the disturbance force is MASS * accel.",
             applet_units="kg", fork_fixed=FORK_MASS_KG),
    Exported("observer.k_scale_kg", 22, "THR_SCALE", "Thrust model scale",
             "Thrust T = (THR_SCALE*u + THR_OFS)*g with u = motors:get_throttle(); only the "
             "vertical disturbance force uses it.", user="Advanced", applet_units="kg",
             fork_fixed=FORK_THRUST_SCALE_KG, default=FORK_THRUST_SCALE_KG,
             source="[fork] AP_Observer.h THRUST_SCALE"),
    Exported("observer.k_offset_kg", 23, "THR_OFS", "Thrust model offset",
             "See THR_SCALE.", user="Advanced", applet_units="kg",
             fork_fixed=FORK_THRUST_OFFSET_KG, default=FORK_THRUST_OFFSET_KG,
             source="[fork] AP_Observer.h THRUST_OFFSET"),
    Exported("applet.rc_enable_fn", 24, "RC_EN", "Swing correction switch",
             "RCx_OPTION number of the switch that turns the correction on (high position) "
             "while the EKF keeps running; 0 = no switch (always on).",
             values=tuple(SCRIPTING_AUX.items()), default=0.0, unit="enum",
             lo=0.0, hi=307.0, fork_note="the fork uses RC7_OPTION 47 for its switch"),
    Exported("applet.rc_reset_fn", 25, "RC_RST", "Swing EKF reset switch",
             "RCx_OPTION number of the switch that resets the EKF and the fade when moved to "
             "high; 0 = none.",
             values=tuple(SCRIPTING_AUX.items()), default=0.0, unit="enum",
             lo=0.0, hi=307.0, fork_note="the fork uses RC8_OPTION 48 for its reset"),
    Exported("applet.reset", 26, "RESET", "Swing EKF reset",
             "Set to 1 to reset the EKF and the fade; the script sets it back to 0.",
             values=((0, "Run"), (1, "Reset now")), default=0.0, unit="flag",
             lo=0.0, hi=1.0, fork_note="a command, not a setting"),
    # The observer's robustness gates (swingjax/sim/observer.py; the fork's gated version of
    # AP_Observer, research notes A.1b). Off by default, as in params.py: off is the paper's EKF.
    _gate("observer.gate_energy", 27, "EN_GATE", "Swing EKF energy gate",
          "1: while the band power of the measured force says there is no swing (the gate starts "
          "closed, opens when the band RMS reaches EN_ON, closes when it falls to EN_OFF), the "
          "frequency is held and zeros are fed to the EKF, so d and d_dot decay instead of ringing on.",
          "EKF_EN_GAT code default 1", fork="OBS_EKF_EN_GAT"),
    Exported("observer.en_on_n", 28, "EN_ON", "Energy gate open level",
             "The energy gate opens when the band RMS sqrt(EMA((LPF2p(EN_FAST) - LPF2p(EN_SLOW))^2)) "
             "of the measured force reaches EN_ON.", user="Advanced", applet_units="N",
             fork_name="OBS_EKF_EN_ON"),
    Exported("observer.en_off_n", 29, "EN_OFF", "Energy gate close level",
             "The open energy gate closes when the band RMS falls to EN_OFF (used as "
             "min(EN_OFF, EN_ON)).", user="Advanced", applet_units="N", fork_name="OBS_EKF_EN_OFF"),
    Exported("observer.en_tau_s", 30, "EN_TAU", "Energy gate time constant",
             "Time constant of the exponential average of the band power.", user="Advanced",
             applet_units="s", fork_name="OBS_EKF_EN_TAU"),
    Exported("observer.en_fast_hz", 31, "EN_FAST", "Energy band upper edge",
             "Cutoff of the faster of the two 2nd-order Butterworth low-passes (LowPassFilter2p) "
             "whose difference is the band.", user="Advanced", applet_units="Hz",
             fork_fixed=0.80),  # [fork] AP_Observer::init hard-codes 0.8 Hz
    Exported("observer.en_slow_hz", 32, "EN_SLOW", "Energy band lower edge",
             "Cutoff of the slower of the two low-passes of the energy band.", user="Advanced",
             applet_units="Hz", fork_fixed=0.25),  # [fork] AP_Observer::init hard-codes 0.25 Hz
    _gate("observer.gate_amp", 33, "AMP_GATE", "Swing EKF amplitude gate",
          "1: a sample with |F| <= F_HOLD holds the frequency and is fed to the EKF as 0; a sample "
          "with |F| >= F_REJ is not used at all (prediction only).",
          "always on in the fork",
          note="the fork always applies its amplitude hold and reject (OBS_EKF_FHOLD, OBS_EKF_FREJ)"),
    Exported("observer.f_hold_n", 34, "F_HOLD", "Amplitude gate hold level",
             "A measured force |F| at or below F_HOLD holds the frequency and is fed as 0.",
             user="Advanced", applet_units="N", fork_name="OBS_EKF_FHOLD"),
    Exported("observer.f_rej_n", 35, "F_REJ", "Amplitude gate reject level",
             "A measured force |F| at or above F_REJ is not used (used as max(F_REJ, F_HOLD + "
             "0.001)).", user="Advanced", applet_units="N", fork_name="OBS_EKF_FREJ"),
    _gate("observer.gate_nis", 36, "NIS_GATE", "Swing EKF NIS gate",
          "1: a sample whose normalised innovation squared NIS = r^2/S exceeds NIS_MAX is weighted "
          "down (R scaled by NIS/NIS_MAX, at most 50 times); above NIS_MAX*NIS_REJ it is not used "
          "(prediction only). The innovation clip INN_MAX applies either way.",
          "EKF_RB_EN code default 1", fork="OBS_EKF_RB_EN",
          note="0 also turns the fork's innovation clip off (swingjax clips always)"),
    Exported("observer.nis_max", 37, "NIS_MAX", "NIS gate level",
             "NIS above which the measurement noise R is scaled by NIS/NIS_MAX.", user="Advanced",
             fork_name="OBS_EKF_NIS_MAX"),
    Exported("observer.rb_nis", 38, "NIS_REJ", "NIS gate reject factor",
             "A sample with NIS above NIS_MAX*NIS_REJ is not used (NIS_REJ below 1 counts as 1).",
             user="Advanced", fork_name="OBS_EKF_RB_NIS"),
    _gate("observer.gate_nan", 39, "NAN_GUARD", "Swing EKF NaN guard",
          "1: every IMU sample goes to the EKF, and an axis whose state becomes non-finite restarts "
          "(d = d_dot = c = 0, P = P0*I) keeping its frequency; the energy gate ignores such a "
          "sample. 0: a non-finite sample counts as missing (prediction only), and a non-finite "
          "state restarts the whole estimator.",
          "always on in the fork", note="the fork always applies its NaN guard"),
    _gate("observer.shared_w", 40, "FRQ_SHARED", "Shared swing frequency",
          "1: one frequency for X and Y (one pendulum): after each step both axes take the "
          "1/variance-weighted mean of the frequencies of the axes that updated theirs; an axis "
          "whose innovation exceeds INN_MAX is left out.",
          "the fork has none", note="the fork estimates the frequency of each axis on its own"),
    # Gain schedule (swingjax/sim/mass_estimate.py, damper.schedule_step). The fork has none:
    # its OBS_CORR_GAIN is a fixed k_c, so KC_MODE 1 is refused for it and the rest is listed.
    Exported("damper.kc_mode", 41, "KC_MODE", "Swing gain mode",
             "0: the gain is KC. 1: the gain is scheduled to hold the lean feedback G = k_c m_L g / MASS "
             "at G_TGT, with the payload mass m_L estimated from the hover thrust (THR_SCALE, THR_OFS "
             "must fit this vehicle), clipped to [KC_MIN, KC_MAX] and rate limited by KC_RATE, rising only "
             "once the estimate has settled (MEST_SETTLE); until a payload is detected the gain is KC "
             "clipped the same way.",
             values=((0, "Fixed KC"), (1, "Scheduled from payload mass")),
             fork_fixed=0.0, fork_note=_NO_SCHEDULE),
    Exported("damper.g_target", 42, "G_TGT", "Swing lean feedback target",
             "Lean feedback G* the schedule holds: k_c = G_TGT*MASS/(m_L*g) (KC_MODE 1).",
             fork_note=_NO_SCHEDULE),
    Exported("damper.kc_min", 43, "KC_MIN", "Scheduled gain lower limit",
             "Lower clip of the scheduled k_c (KC_MODE 1); must not exceed KC_MAX.",
             fork_note=_NO_SCHEDULE),
    Exported("damper.kc_max", 44, "KC_MAX", "Scheduled gain upper limit",
             "Upper clip of the scheduled k_c (KC_MODE 1): a light or missed payload never gets "
             "more gain than this.", fork_note=_NO_SCHEDULE),
    Exported("damper.kc_rate", 45, "KC_RATE", "Scheduled gain rate limit",
             "Largest change of the scheduled k_c per second (KC_MODE 1).", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_tau_s", 46, "MEST_TAU", "Payload mass filter time constant",
             "Time constant of the first-order filter over the per-swing-period mass (the first "
             "accepted period sets the estimate).", user="Advanced", applet_units="s",
             fork_note=_NO_SCHEDULE),
    Exported("damper.mest_thr_min", 47, "MEST_THR", "Payload mass throttle gate",
             "A sample with motors:get_throttle() below this (spool-up, landed) is not used.",
             user="Advanced", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_tilt_max_rad", 48, "MEST_TILT", "Payload mass tilt gate",
             "A sample with the vehicle tilted more than this is not used.", user="Advanced",
             applet_units="rad", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_acc_max_m_s2", 49, "MEST_ACC", "Payload mass climb gate",
             "A swing period whose mean vertical acceleration exceeds this (climb, descent) is not "
             "used.", user="Advanced", applet_units="m/s/s", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_lift_kg", 50, "MEST_LIFT", "Payload detection mass",
             "Below this estimated mass no payload hangs (none, or resting on the ground): the "
             "gain is KC.", user="Advanced", applet_units="kg", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_stale_s", 51, "MEST_STALE", "Payload mass sample age limit",
             "A sample whose throttle is older than this is not used. The script reads the live "
             "throttle each call, so its age is how late the call is beyond the 10 ms schedule (the "
             "time without a throttle sample); a nil or non-finite throttle is never used.",
             user="Advanced", applet_units="s", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_settle_kg", 52, "MEST_BAND", "Payload mass settled band",
             "A swing period agrees when its mass differs from the estimate before it by at most "
             "MEST_BAND + MEST_BAND_R * that estimate. The scheduled gain may rise only after "
             "MEST_SETTLE such periods in a row (it may always fall).", user="Advanced",
             applet_units="kg", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_settle_rel", 53, "MEST_BAND_R", "Payload mass settled band, relative",
             "The part of the settled band proportional to the estimate (see MEST_BAND).",
             user="Advanced", fork_note=_NO_SCHEDULE),
    Exported("damper.mest_settle_n", 54, "MEST_SETTLE", "Payload mass settled periods",
             "Agreeing swing periods in a row after which the estimate is settled and the scheduled "
             "gain may rise towards its target; until then it holds or falls (after a drop the "
             "filtered estimate passes through light masses). 0: it may always rise.",
             user="Advanced", fork_note=_NO_SCHEDULE),
)
BY_KEY = {row.key: row for row in PARAMETERS}
# The fork's names that exist only in its gated version (research notes A.2 "gated-version extras").
FORK_GATED_ONLY = ("OBS_EKF_NIS_MAX", "OBS_EKF_EN_GAT", "OBS_EKF_EN_ON", "OBS_EKF_EN_OFF",
                   "OBS_EKF_EN_TAU", "OBS_EKF_FHOLD", "OBS_EKF_FREJ", "OBS_EKF_RB_EN", "OBS_EKF_RB_NIS")
# Units ArduPilot's parameter docs know, for the SI units of params.py (others: none, said in text).
_SI_UNIT_TEXT = {"N^2": "N^2", "N^2/s^2": "N^2/s^2", "rad^2/s^2": "(rad/s)^2",
                 "rad/(m/s^2)": "rad/(m/s/s)", "-": "", "flag": "", "enum": ""}


def defaults() -> dict[str, float]:
    """Every exported key with its default in SI units."""
    return {row.key: row.default_si() for row in PARAMETERS}


# ---------------------------------------------------------------------------------------------
# numbers


def as_float32(value) -> float:
    """The float32 the vehicle stores for `value`, as a Python float (-0 becomes 0)."""
    f = float(np.float32(value))
    return 0.0 if f == 0.0 else f


def format_value(value) -> str:
    """The shortest decimal that reads back as float32(value) (positional where readable)."""
    f = np.float32(as_float32(value))
    if f == 0.0:
        return "0"
    if 1e-4 <= abs(f) < 1e16:
        return np.format_float_positional(f, unique=True, trim="-")
    return np.format_float_scientific(f, unique=True, trim="-")


def fmt_si(v: float) -> str:
    return f"{v:.6g}"


# ---------------------------------------------------------------------------------------------
# values -> target parameters


def check_name(name: str, where: str) -> None:
    if not NAME_RE.match(name):
        raise ExportError(f"parameter name {name!r} must match ^[A-Z][A-Z_0-9]*$ ({where})")
    if len(name) > NAME_MAX:
        raise ExportError(f"parameter name {name!r} has {len(name)} characters, more than "
                          f"ArduPilot's {NAME_MAX} ({where})")


def target_values(values: dict | None, target: str = "applet", where: str = "values"):
    """[(name, float32 value, row)] of one target, in table order; `values` (SI, dotted keys)
    override the defaults. Raises ExportError on unknown keys, out-of-range values, names
    ArduPilot would not take and fork-hard-coded values that differ."""
    if target not in TARGETS:
        raise ExportError(f"target {target!r} must be one of {', '.join(TARGETS)} ({where})")
    values = dict(values or {})
    unknown = sorted(set(values) - set(BY_KEY))
    if unknown:
        raise ExportError(f"{unknown[0]!r} is not an exported parameter ({where}); exported: "
                          f"{', '.join(BY_KEY)}")
    merged = defaults()
    for key, value in values.items():
        try:
            merged[key] = float(value)
        except (TypeError, ValueError):
            raise ExportError(f"{key} = {value!r} is not a number ({where})") from None
    _check_cross(merged, where)
    out = []
    for row in PARAMETERS:
        v_si = merged[row.key]
        if not math.isfinite(v_si):
            raise ExportError(f"{row.key} = {v_si} is not a finite number ({where})")
        name = row.full_name(target)
        if name is None:
            if target == "obs-fork" and row.fork_fixed is not None \
                    and as_float32(v_si) != as_float32(row.fork_fixed):
                why = row.fork_note or f"the fork hard-codes {fmt_si(row.fork_fixed)} (libraries/AP_Observer)"
                raise ExportError(
                    f"{row.key} = {fmt_si(v_si)} cannot be exported to the obs-fork target: {why}; "
                    f"use the applet target ({where})")
            continue
        check_name(name, where)
        v_t = as_float32(row.to_target(v_si, target))
        _check_range(row, name, v_t, target, where)
        out.append((name, v_t, row))
    return out


def _check_cross(merged: dict, where: str) -> None:
    if not merged["observer.w_min_rad_s"] < merged["observer.w_max_rad_s"]:
        raise ExportError(f"observer.w_min_rad_s = {fmt_si(merged['observer.w_min_rad_s'])} "
                          f"must be below observer.w_max_rad_s = "
                          f"{fmt_si(merged['observer.w_max_rad_s'])} rad/s ({where})")
    if not merged["damper.kc_min"] <= merged["damper.kc_max"]:
        raise ExportError(f"damper.kc_min = {fmt_si(merged['damper.kc_min'])} must not exceed "
                          f"damper.kc_max = {fmt_si(merged['damper.kc_max'])} ({where})")


def _check_range(row: Exported, name: str, v_t: float, target: str, where: str) -> None:
    lo, hi, lo_open = target_range(row, target)
    f32 = np.float32
    bad_lo = f32(v_t) <= f32(lo) if lo_open else f32(v_t) < f32(lo)
    if bad_lo or f32(v_t) > f32(hi):
        bracket = "(" if lo_open else "["
        unit = target_unit(row, target)
        raise ExportError(f"{name} = {format_value(v_t)} is outside its range "
                          f"{bracket}{fmt_si(lo)}, {fmt_si(hi)}]{' ' + unit if unit else ''} "
                          f"({row.key}, {where})")
    if row.values is not None and v_t not in {float(v) for v, _ in row.values}:
        allowed = ", ".join(f"{v}" for v, _ in row.values)
        raise ExportError(f"{name} = {format_value(v_t)} must be one of {allowed} ({row.key}, {where})")


def target_range(row: Exported, target: str) -> tuple[float, float, bool]:
    """The documented range in the target's units (lo, hi, lo_open)."""
    lo, hi, lo_open = row.range_si(target)
    a, b = row.to_target(lo, target), row.to_target(hi, target)
    if a > b:  # a negative scale (W_FREEZE = 1 - freq_online) swaps the ends
        a, b = b, a
    return a, b, lo_open


def target_unit(row: Exported, target: str) -> str:
    if target == "applet" and row.applet_units:
        return row.applet_units
    unit = row.meta().get("unit") or ""
    return _SI_UNIT_TEXT.get(unit, unit)
