"""ArduPilot parameter files for the tuned damper: one table, two targets, a reader, the applet's docs.

One source of truth: `PARAMETERS` lists every exported parameter once. Each row points at a field
of swingjax/sim/params.py (its unit, source, default and range come from the field metadata) or, for
the few settings that exist only on the vehicle (enable, RC switches), carries its own. From
that table come
  * `write_param_file`: `.param` files for the onboard Lua applet (`target="applet"`, names
    `SWNG_*`) or for the authors' C++ observer (`target="obs-fork"`, names `OBS_*`);
  * `generate_param_docs`: the `@Param` blocks and `param:add_param` lines of
    swingjax/vehicle/onboard/swing_damper.lua (kept in the file between marker comments;
    `sync_applet_docs` rewrites them, a test checks they are in sync).

Units. Values handed to this module are in the SI units of params.py (rad/s, rad, N, s, kg).
The applet takes frequencies in Hz (what users think in; DESIGN.md "Conventions") and
everything else in the SI unit of params.py; the fork takes everything in SI (rad/s). The
fork's W_FREEZE is 1 - params.Observer.freq_online. Each row's `applet_scale` / `fork_scale`
(+ `fork_offset`) is the conversion: target value = offset + scale * SI value.

Ranges. A row's range is the params.py range (one source: simulate, sweep and export accept and
refuse the same values), unless the fork documents a narrower one for its own parameter
(docs/research-notes.md A.2: CORR_GAIN 0..1, PRED_TIME 0..0.5). Open lower bounds (params.py
`lo_open`) stay open.

Values. The vehicle stores every parameter as float32, so each value is rounded to float32 and
written as the shortest decimal that reads back as that same float32 (numpy's `unique`
formatting). `read_param_file` returns exactly the numbers written (float(text)); the float32 of
every value read equals the float32 written, and writing what was read gives the same file.

The fork hard-codes some numbers the applet takes as parameters (vehicle mass 1.4 kg, thrust
6.3157 u - 0.9995, P0 = 10 I: AP_Observer.h, research notes A.1; the energy band's 0.8 / 0.25 Hz:
AP_Observer::init of its gated version, A.1b); exporting another value to the fork is refused,
because the vehicle would not run what was tuned. Settings the fork lacks (enable, amplitude
freeze, RC switches, the switches of the gates it always applies or never has: amplitude gate,
NaN guard, shared frequency) are listed in `#` lines of an obs-fork file, with the notes on
names whose meaning differs (OBS_EKF_RB_EN also switches the fork's innovation clip). The gates'
thresholds and switches map to the fork's gated-version names (OBS_EKF_EN_GAT ... OBS_EKF_RB_NIS),
which that version has instead of the fade (OBS_FADE_*); the file says so.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np

import swingjax
from swingjax.engine import grid
from swingjax.sim import params as P
from swingjax.engine import spec as SP
from swingjax.engine.store import write_atomic

# Scripting parameter table of the applet. Key: ArduPilot keys are 0..200 and must be unique on a
# vehicle; 167 is not used by any applet the research notes list (12, 49, 70, 73, 81, 82 =
# copter-slung-payload SLUP_, 90, 93, 100, 106, 109+, 110, 117, 119, 121, 135, 138, 140, 142,
# 157, 180, 187) nor by any script in the search index (checked 2026-12). Prefix "SWNG_" is not
# used there either; with it a name has at most 11 characters.
TABLE_KEY = 167
PREFIX = "SWNG_"
APPLET_PATH = Path(__file__).resolve().parent / "onboard" / "swing_damper.lua"
FORMATS = ("missionplanner", "mavproxy")
TARGETS = ("applet", "obs-fork")
NAME_RE = re.compile(r"^[A-Z][A-Z_0-9]*$")
NAME_MAX = 16  # AP_MAX_NAME_SIZE: ArduPilot parameter names, prefix included
DOCS_BEGIN = "-- BEGIN GENERATED PARAMETERS (swingjax.vehicle.export.sync_applet_docs; do not edit by hand)"
DOCS_END = "-- END GENERATED PARAMETERS"
TWO_PI = 2.0 * math.pi
# The hand-written fork's constants (AP_Observer.h, research notes A.1) for the rows it has no
# parameter for.
FORK_MASS_KG = 1.4
FORK_THRUST_SCALE_KG = 6.3157
FORK_THRUST_OFFSET_KG = -0.9995
FORK_P0 = 10.0
SCRIPTING_AUX = {0: "None", **{300 + i: f"Scripting{i + 1}" for i in range(8)}}  # RCx_OPTION 300..307


class ExportError(P.ParamError):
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
        meta = P.field_meta(group, name)
        return {**meta, "source": self.source or meta.get("source")}

    def default_si(self) -> float:
        if self.default is not None:
            return float(self.default)
        group, _, name = self.key.partition(".")
        return float(getattr(getattr(P.SimParams(), group), name))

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
    # Gain schedule (issue 18; swingjax/sim/mass_estimate.py, damper.schedule_step). The fork has none:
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


def _fmt_si(v: float) -> str:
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
                why = row.fork_note or f"the fork hard-codes {_fmt_si(row.fork_fixed)} (libraries/AP_Observer)"
                raise ExportError(
                    f"{row.key} = {_fmt_si(v_si)} cannot be exported to the obs-fork target: {why}; "
                    f"use the applet target ({where})")
            continue
        check_name(name, where)
        v_t = as_float32(row.to_target(v_si, target))
        _check_range(row, name, v_t, target, where)
        out.append((name, v_t, row))
    return out


def _check_cross(merged: dict, where: str) -> None:
    if not merged["observer.w_min_rad_s"] < merged["observer.w_max_rad_s"]:
        raise ExportError(f"observer.w_min_rad_s = {_fmt_si(merged['observer.w_min_rad_s'])} "
                          f"must be below observer.w_max_rad_s = "
                          f"{_fmt_si(merged['observer.w_max_rad_s'])} rad/s ({where})")
    if not merged["damper.kc_min"] <= merged["damper.kc_max"]:
        raise ExportError(f"damper.kc_min = {_fmt_si(merged['damper.kc_min'])} must not exceed "
                          f"damper.kc_max = {_fmt_si(merged['damper.kc_max'])} ({where})")


def _check_range(row: Exported, name: str, v_t: float, target: str, where: str) -> None:
    lo, hi, lo_open = target_range(row, target)
    f32 = np.float32
    bad_lo = f32(v_t) <= f32(lo) if lo_open else f32(v_t) < f32(lo)
    if bad_lo or f32(v_t) > f32(hi):
        bracket = "(" if lo_open else "["
        unit = target_unit(row, target)
        raise ExportError(f"{name} = {format_value(v_t)} is outside its range "
                          f"{bracket}{_fmt_si(lo)}, {_fmt_si(hi)}]{' ' + unit if unit else ''} "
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


# ---------------------------------------------------------------------------------------------
# writing and reading files


def render_param_file(values: dict | None, fmt: str = "missionplanner", target: str = "applet",
                      provenance=(), where: str = "values") -> str:
    """The text of a parameter file (see write_param_file)."""
    return _render(values, fmt, target, provenance, where)[0]


def _render(values, fmt, target, provenance, where):
    if fmt not in FORMATS:
        raise ExportError(f"format {fmt!r} must be one of {', '.join(FORMATS)} ({where})")
    rows = target_values(values, target, where)
    sep = "," if fmt == "missionplanner" else " "
    head = [f"swingjax {swingjax.__version__} parameter file, target {target}: "
            + ("swingjax/vehicle/onboard/swing_damper.lua "
               f"(param table key {TABLE_KEY}, prefix {PREFIX})" if target == "applet"
               else "the authors' AP_Observer fork (OBS_ parameters)"),
            f"written {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M:%S')} UTC; "
            "values rounded to float32 as the vehicle stores them"]
    for item in provenance:
        head.extend(str(item).splitlines() or [""])
    merged = {**defaults(), **{k: float(v) for k, v in (values or {}).items()}}
    head.extend(_lean_feedback_note(merged, target))
    if target == "obs-fork":
        head.append(f"{', '.join(FORK_GATED_ONLY)}: only in the fork's gated version of AP_Observer, "
                    "which has no fade (it reuses the FADE_ indices); OBS_FADE_*: only in its fade "
                    "version. A vehicle reports the names it does not have.")
        missing: dict[str, list[str]] = {}  # rows the fork lacks, one line per reason
        for row in PARAMETERS:
            if row.fork_name is None and (row.fork_fixed is None or row.fork_note):
                missing.setdefault(row.fork_note, []).append(f"{row.key} = {_fmt_si(merged[row.key])}")
            elif row.fork_name is not None and row.fork_note:
                head.append(f"{row.fork_name}: {row.fork_note}")
        head.extend(f"not on the fork: {', '.join(keys)} ({note})" for note, keys in missing.items())
    lines = ["# " + _printable(h) if h else "#" for h in head]
    lines += [f"{name}{sep}{format_value(v)}" for name, v, _ in rows]
    return "\n".join(lines) + "\n", rows


# What the lean_feedback study found with ArduPilot's default attitude loop: damping up to a lean
# feedback gain of ~0.4, pumping from ~0.5 (evaluate.lean_feedback_gain; README, Findings).
LEAN_FEEDBACK_DAMPS_UP_TO = 0.4
# The g of the schedule's k_c = G* m_Q / (m_L g): the thrust model's (params.Observer.g_m_s2,
# the applet's THRUST_G), which is not exported.
SCHEDULE_G_M_S2 = P.Observer().g_m_s2


def lean_feedback_per_kg(merged: dict, target: str) -> float:
    """G = k_c m_L g / m_Q per kg of payload on the path `target` flies (evaluate.lean_feedback_gain;
    the fork's injection carries its settled factor at the default attitude loop)."""
    from swingjax.analysis import evaluate  # JAX: only once the values have been checked
    path = SP.PATH_SETTINGS[SP.TARGET_PATH[target]]
    one_kg = P.with_values(P.SimParams(), {"damper.kc": merged["damper.kc"], "observer.mass_kg": merged["observer.mass_kg"],
                                           "payload.mass_kg": 1.0, **path}, where="export")
    return float(evaluate.lean_feedback_gain(one_kg))


def _schedule_note(merged: dict) -> list[str]:
    """Header line of a scheduled gain: the payload masses over which it holds G*."""
    if merged["damper.kc_mode"] < 0.5:
        return []
    g_star, m_q, g = merged["damper.g_target"], merged["observer.mass_kg"], SCHEDULE_G_M_S2
    lo, hi = merged["damper.kc_min"], merged["damper.kc_max"]
    light = g_star * m_q / (hi * g) if hi > 0 else math.inf
    heavy = (f" to {g_star * m_q / (lo * g):.3g} kg (heavier: k_c = KC_MIN {lo:.3g}, more G)" if lo > 0
             else " up")
    return [f"k_c scheduled (KC_MODE 1): k_c = G* m_Q / (m_L g) holds the lean feedback at G* = {g_star:.3g} for "
            f"payloads from {light:.3g} kg (lighter: k_c = KC_MAX {hi:.3g}, less G){heavy}; m_L is estimated "
            f"from the hover thrust, so THR_SCALE and THR_OFS must fit this vehicle (swingjax identify); "
            f"until a payload is detected k_c = KC"]


def _lean_feedback_note(merged: dict, target: str) -> list[str]:
    """Header lines: the payload mass up to which this k_c stays inside the simulated boundary."""
    if merged["damper.kc"] <= 0.0:
        return _schedule_note(merged)
    per_kg = lean_feedback_per_kg(merged, target)
    via = ""
    if target == "obs-fork":
        from swingjax.analysis import evaluate
        amp = float(evaluate.fork_amplification(P.SimParams().flight))
        via = (f" through the fork's per-loop injection (x{amp:.3g}, (ATC_INPUT_TC - 1/ATC_ANG_PIT_P) x 400 Hz at "
               "the defaults: the vehicle settles against the correction)")
    return [f"lean feedback G = k_c m_L g / m_Q = {per_kg:.3g} per kg of payload{via}; swingjax's model "
            f"damps up to |G| ~ {LEAN_FEEDBACK_DAMPS_UP_TO:g} with ArduPilot's default attitude loop and pumps "
            f"from ~0.5 (studies/lean_feedback), i.e. payloads up to {LEAN_FEEDBACK_DAMPS_UP_TO / abs(per_kg):.3g} kg "
            "at this gain; check yours before flying"] + _schedule_note(merged)


def _printable(text: str) -> str:
    return "".join(c if c.isprintable() else " " for c in text).rstrip()


def write_param_file(values: dict | None, path, fmt: str = "missionplanner",
                     target: str = "applet", provenance=(), force: bool = False,
                     where: str = "values") -> dict[str, float]:
    """Write an ArduPilot parameter file atomically; returns {name: value written}.

    values: SI values by dotted params.py key (see PARAMETERS); missing keys take the defaults.
    fmt: "missionplanner" (NAME,VALUE) or "mavproxy" (NAME VALUE). target: "applet" (SWNG_*)
    or "obs-fork" (OBS_*). provenance: lines written as `#` comments. An existing file is kept
    unless force.
    """
    path = Path(path)
    text, rows = _render(values, fmt, target, provenance, where)
    if path.exists() and not force:
        raise ExportError(f"{path} exists; not overwritten without force")
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8", newline="\n"))
    # what a reader gets back: the decimals written (each reads as the float32 exported)
    return {name: float(format_value(v)) for name, v, _ in rows}


_NUMBER_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def read_param_file(path) -> dict[str, float]:
    """Parse a Mission Planner (NAME,VALUE) or MAVProxy (NAME VALUE) file, in file order.

    `#` starts a comment (whole line or after the value, as pymavlink reads it); blank lines
    are skipped. Any other line that is not exactly a valid name and a finite decimal number,
    or a name given twice, is an ExportError naming the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read parameter file {path}: {e}") from None
    out: dict[str, float] = {}
    first_line: dict[str, int] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{path}:{n}"
        tokens = [t for t in re.split(r"[,\s]+", line) if t]
        if len(tokens) != 2 or line.count(",") > 1:
            raise ExportError(f"line {raw.strip()!r} is not 'NAME,VALUE' or 'NAME VALUE' ({where})")
        name, value = tokens
        check_name(name, where)
        if not _NUMBER_RE.match(value):
            raise ExportError(f"{name} = {value!r} is not a decimal number ({where})")
        if name in out:
            raise ExportError(f"{name} is given twice (lines {first_line[name]} and {n}) ({path})")
        out[name] = float(value)
        first_line[name] = n
    return out


def values_from_file(path, target: str = "applet") -> dict[str, float]:
    """SI values by dotted key from a file written for `target` (the inverse of the export)."""
    by_name = {row.full_name(target): row for row in PARAMETERS if row.full_name(target)}
    out = {}
    for name, v in read_param_file(path).items():
        row = by_name.get(name)
        if row is None:
            continue  # other vehicle parameters in the same file
        scale = row.applet_scale if target == "applet" else row.fork_scale
        offset = 0.0 if target == "applet" else row.fork_offset
        out[row.key] = (v - offset) / scale
    return out


# ---------------------------------------------------------------------------------------------
# the CLI's entry point


def export(source, out, fmt: str = "missionplanner", target: str = "applet",
           force: bool = False, provenance=(), overrides: dict | None = None,
           payload_mass_kg: float | None = None) -> dict[str, float]:
    """Write `out` from a tuned TOML file (DIR/tuned.toml: `from_tuned`) or from a dict of SI values
    by dotted key (`given_values`). `overrides` (dotted key: SI value, the CLI's --set) go on top.

    Both refuse (ExportError) what swingjax cannot vouch for: a target whose injection path the
    sweep did not simulate, a k_c outside what it found safe, a setting other than the one
    simulated; for given values, a k_c whose lean feedback at `payload_mass_kg` is past the
    model's damping boundary. With `force` the file is written anyway, and each such warning
    goes into its header (force also overwrites an existing `out`).
    """
    overrides = dict(overrides or {})
    if isinstance(source, (str, os.PathLike)):
        values, prov, warnings, where = from_tuned(source, target, overrides)
    else:
        values = {**dict(source), **overrides}
        target_values(values, target, "values")  # ranges first: the lean-feedback check loads JAX
        prov, warnings = given_values(values, target, payload_mass_kg)
        where = "values"
    if warnings and not force:
        raise ExportError(f"{warnings[0]}; pass --force to write it anyway (with the warning in the header)")
    prov = prov + [f"WARNING (written with --force): {w}" for w in warnings] + list(provenance)
    return write_param_file(values, out, fmt, target, prov, force, where)


def _read_tuned(path: Path) -> tuple[dict, bytes]:
    try:
        raw = path.read_bytes()
        doc = tomllib.loads(raw.decode("utf-8"))
    except IsADirectoryError:
        raise ExportError(f"--from {path}: is a folder; give DIR/tuned.toml") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ExportError(f"cannot read tuned values from {path}: {e}") from None
    if not isinstance(doc.get("values"), dict) or not doc["values"]:
        raise ExportError(f"{path} has no [values] table of tuned constants")
    return doc, raw


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def _numbers(table, what: str, where: str) -> dict:
    if not isinstance(table, dict):
        raise ExportError(f"{what} is not a table ({where})")
    for k, v in table.items():
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) if not isinstance(v, list) else \
            all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok:
            raise ExportError(f"{what}.{k} = {v!r} is not a number ({where})")
    return table


def from_tuned(path, target: str, overrides: dict) -> tuple[dict, list, list, str]:
    """(SI values, header lines, warnings, where) for a tuned.toml: its tuned constants on top of
    every fixed setting of the sweep that is a vehicle parameter, so the file holds exactly the
    configuration that was simulated; the rest of the configuration, the spec's hash and the
    safe region go into the header."""
    path = Path(path)
    where = str(path)
    doc, raw = _read_tuned(path)
    tuned = tuned_values(doc["values"], where)
    conf = doc.get("configuration")
    warnings: list[str] = []
    prov = [f"tuned constants from {path} (sha256 {hashlib.sha256(raw).hexdigest()[:16]})"]
    if isinstance(conf, dict):
        fixed = {str(k): float(v) for k, v in _numbers(conf.get("fixed", {}), "configuration.fixed", where).items()}
        swept = _numbers(conf.get("swept", {}), "configuration.swept", where)
        paths = [str(p) for p in conf.get("paths", [])]
        prov.append(f"sweep {conf.get('spec_sha256', '?')} (spec sha256) in "
                    f"{doc.get('source', {}).get('run_dir', '?')}: {conf.get('n_rollouts', '?')} rollouts, "
                    f"scenario {conf.get('scenario', '?')}, {conf.get('duration_s', '?')} s, window "
                    f"{conf.get('window_s', '?')} s, {conf.get('seeds', '?')} seeds, swingjax "
                    f"{conf.get('swingjax_version', '?')}")
    else:
        warnings.append(f"{path} has no [configuration] table (written by an older swingjax tune), so the "
                        f"settings the sweep ran with are unknown and every untuned parameter is a default; "
                        f"run swingjax tune again")
        fixed, swept, paths = {}, {}, []
    flown = SP.TARGET_PATH[target]
    if paths:
        prov.append("injection path simulated: " + "; ".join(SP.path_text(p) for p in paths)
                    + f"; this file's target ({target}) flies {flown}")
        if flown not in paths:
            other = next((t for t, p in SP.TARGET_PATH.items() if p in paths), None)
            warnings.append(f"target {target} flies the {flown} path, but the sweep simulated "
                            f"{', '.join(paths)}; a k_c means something else on another path (the fork's "
                            f"per-loop injection acts about 29 times as strongly, against the correction at rest)"
                            + (f": export with --target {other}" if other else
                               f": sweep with the {flown} path ({'--inject accel' if flown == 'applet' else '--inject attitude --corr-mode fork'})"))
    band = doc.get("band", {}) if isinstance(doc.get("band"), dict) else {}
    if band.get("description"):
        prov.append(f"band: {band['description']}")
    src = doc.get("source", {})
    if isinstance(src, dict):
        prov += [f"source.{k} = {v}" for k, v in src.items() if not isinstance(v, dict)]
    kc_part = doc.get("kc", {}) if isinstance(doc.get("kc"), dict) else {}
    g = lambda table, key: (f"{table[key]:.4g}" if isinstance(table.get(key), (int, float))  # noqa: E731
                            else str(table.get(key, "?")))
    if kc_part.get("tuned"):
        prov.append(f"k_c {g(kc_part, 'value')}: safe (helps or neutral, no diverged seed) up to "
                    f"k_c {g(kc_part, 'largest_safe_kc')} everywhere in the band; picked within "
                    f"{g(kc_part, 'margin')} x that = {g(kc_part, 'kc_limit')}; worst tau ratio "
                    f"{g(kc_part, 'worst_ratio')}")
    gt_part = doc.get("g_target", {}) if isinstance(doc.get("g_target"), dict) else {}
    if gt_part.get("tuned"):
        prov.append(f"G* {g(gt_part, 'value')} (g_target, gain scheduled: KC_MODE 1): safe up to G* "
                    f"{g(gt_part, 'largest_safe_kc')} everywhere in the band; picked within "
                    f"{g(gt_part, 'margin')} x that = {g(gt_part, 'kc_limit')}; worst tau ratio "
                    f"{g(gt_part, 'worst_ratio')}")
    qw_part = doc.get("qw", {}) if isinstance(doc.get("qw"), dict) else {}
    if qw_part.get("tuned"):
        prov.append(f"Q_W {g(qw_part, 'value')}: worst convergence rate "
                    f"{g(qw_part, 'worst_convergence_rate')}, worst median time "
                    f"{g(qw_part, 'worst_median_convergence_time_s')} s (judged on {qw_part.get('judged_on', '?')})")
    # What the sweep simulated, by dotted key: fixed settings, and each swept name's values.
    swept_dotted: dict[str, tuple[str, list]] = {}
    for name, vals in swept.items():
        if name in grid.SWEEPABLE:
            for dotted, arr in grid.leaf_values(name, vals).items():
                swept_dotted[dotted] = (name, [float(x) for x in np.ravel(arr)])
    values = {k: v for k, v in fixed.items() if k in BY_KEY}
    values.update(tuned)
    for dotted, (name, options) in swept_dotted.items():
        if dotted in BY_KEY and dotted not in tuned and dotted not in overrides:
            raise ExportError(f"{name} was swept ({', '.join(f'{v / grid.SWEEPABLE[name].scale:g}' for v in options)}) "
                              f"and is not a tuned constant: choose one of those with --set {name}=VALUE ({where})")
    sim_only = {k: v for k, v in fixed.items() if k not in BY_KEY}
    if sim_only:
        prov.append("simulated with (not vehicle parameters): "
                    + ", ".join(f"{k} = {_fmt_si(v)}" for k, v in sim_only.items()))
    if swept:
        prov.append("swept: " + "; ".join(f"{k} = {', '.join(f'{x:g}' for x in v)}" for k, v in swept.items()))
    defaults_si = defaults()
    base = P.SimParams()
    for dotted, v in overrides.items():
        if dotted.startswith("applet."):
            prov.append(f"set on export: {dotted} = {_fmt_si(v)} (a vehicle-only setting)")
        elif (dotted, True) in (("damper.kc", bool(kc_part.get("tuned"))),
                                ("damper.g_target", bool(gt_part.get("tuned")))):
            part, sym = (kc_part, "k_c") if dotted == "damper.kc" else (gt_part, "G*")
            safe = float(part.get("largest_safe_kc", 0.0))
            if not (0.0 <= v <= safe * (1 + 1e-9)):
                warnings.append(f"{sym} = {v:g} (--set) is outside the region the sweep found safe for "
                                f"{band.get('description', 'the band')}: 0 <= {sym} <= {safe:g}")
            elif v > float(part.get("kc_limit", safe)) * (1 + 1e-9):
                prov.append(f"set on export: {sym} = {v:g}, inside the safe region but beyond the "
                            f"{g(part, 'margin')} margin ({sym} <= {g(part, 'kc_limit')})")
        elif dotted in swept_dotted:
            name, options = swept_dotted[dotted]
            if not any(_close(v, o) for o in options):
                warnings.append(f"--set {name}: {v / grid.SWEEPABLE[name].scale:g} is not one of the swept values "
                                f"({', '.join(f'{o / grid.SWEEPABLE[name].scale:g}' for o in options)})")
        else:
            group, _, leaf = dotted.partition(".")
            simulated = fixed.get(dotted, defaults_si.get(dotted, getattr(getattr(base, group, None), leaf, math.nan)))
            if not _close(float(v), float(simulated)):
                warnings.append(f"--set {dotted} = {_fmt_si(v)} differs from the {_fmt_si(float(simulated))} the "
                                f"sweep simulated")
        if dotted.startswith("applet.") or dotted in BY_KEY:
            values[dotted] = float(v)
        else:
            raise ExportError(f"{dotted!r} is not an exported parameter (--set); exported: {', '.join(BY_KEY)}")
        if not dotted.startswith("applet."):
            prov.append(f"set on export: {dotted} = {_fmt_si(v)}")
    return values, prov, warnings, where


def given_values(values: dict, target: str, payload_mass_kg: float | None) -> tuple[list, list]:
    """(header lines, warnings) for values typed on the command line: nothing simulated them, so the
    one check is the lean feedback of k_c at the payload mass against the model's boundary."""
    prov = ["values given on the command line, not tuned by a sweep: nothing here simulated them"]
    merged = {**defaults(), **{k: float(v) for k, v in values.items() if k in BY_KEY}}
    kc = merged["damper.kc"]
    warnings = []
    if kc > 0.0 and math.isfinite(kc):
        m = float(P.SimParams().payload.mass_kg if payload_mass_kg is None else payload_mass_kg)
        g = lean_feedback_per_kg(merged, target) * m
        if abs(g) > LEAN_FEEDBACK_DAMPS_UP_TO:
            warnings.append(f"k_c = {kc:g} with a {m:g} kg payload{' (the default; give yours with --payload-mass)' if payload_mass_kg is None else ''} "
                            f"is a lean feedback G = {g:.3g} on the {SP.TARGET_PATH[target]} path, past the "
                            f"|G| ~ {LEAN_FEEDBACK_DAMPS_UP_TO:g} up to which swingjax's model damps (far past it the "
                            f"simulated vehicle flips); tune k_c with swingjax sweep and swingjax tune")
    if merged["damper.kc_mode"] >= 0.5 and merged["damper.g_target"] > LEAN_FEEDBACK_DAMPS_UP_TO:
        warnings.append(f"G* = {merged['damper.g_target']:g} (g_target, KC_MODE 1) is past the |G| ~ "
                        f"{LEAN_FEEDBACK_DAMPS_UP_TO:g} up to which swingjax's model damps; tune it with "
                        f"swingjax sweep --set kc_mode=1 --param g_target and swingjax tune")
    return prov, warnings


def tuned_values(raw: dict, where: str) -> dict[str, float]:
    """{sweep name (swingjax.engine.grid) or dotted key: value} -> {exported dotted key: SI value}."""
    out = {}
    for key, value in raw.items():
        if isinstance(value, dict):  # a dotted key written as a TOML sub-table
            out.update(tuned_values({f"{key}.{k}": v for k, v in value.items()}, where))
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ExportError(f"{key} = {value!r} is not a number ({where})")
        if key in BY_KEY:
            out[key] = float(value)
            continue
        sweep = grid.SWEEPABLE.get(key)
        targets = [k for k in ((sweep.dotted, *sweep.also) if sweep else ()) if k in BY_KEY]
        if not targets:
            raise ExportError(f"{key!r} is not an exported parameter ({where}); exported: "
                              f"{', '.join(BY_KEY)}")
        for dotted in targets:
            out[dotted] = float(value) * sweep.scale
    return out


# ---------------------------------------------------------------------------------------------
# the applet's parameter section


def generate_param_docs() -> str:
    """The applet's parameter section: the table, `@Param` blocks and `add_param` bindings.

    Each binding passes the documented range to the applet, which refuses to inject anything
    while a parameter is outside it.
    """
    n = len(PARAMETERS)
    lines = [
        DOCS_BEGIN,
        f"local PARAM_TABLE_KEY = {TABLE_KEY}",
        f'local PARAM_TABLE_PREFIX = "{PREFIX}"',
        f'assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, {n}), "could not add param table")',
        "",
        "-- P.NAME: the Parameter object; P_RANGE.NAME: {lo, hi, lo_open} of its documented range",
        "local P = {}",
        "local P_RANGE = {}",
        "local function bind_add_param(name, idx, default_value, lo, hi, lo_open)",
        "    assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value),",
        "           string.format(\"could not add param %s\", PARAM_TABLE_PREFIX .. name))",
        "    P_RANGE[name] = {lo, hi, lo_open}",
        "    return Parameter(PARAM_TABLE_PREFIX .. name)",
        "end",
    ]
    for row in sorted(PARAMETERS, key=lambda r: r.index):
        lo, hi, lo_open = target_range(row, "applet")
        meta = row.meta()
        unit_text = target_unit(row, "applet")
        desc = row.description
        if not row.applet_units and unit_text:
            desc += f" Unit: {unit_text}."
        desc += f" Default from {meta.get('source')}." if meta.get("source") else ""
        lines += ["", "--[[", f"  // @Param: {PREFIX}{row.name}",
                  f"  // @DisplayName: {row.display}",
                  f"  // @Description: {desc}"]
        if row.values is not None:
            lines.append("  // @Values: " + ",".join(f"{v}:{label}" for v, label in row.values))
        else:
            lines.append(f"  // @Range: {format_value(lo)} {format_value(hi)}")
        if row.applet_units:
            lines.append(f"  // @Units: {row.applet_units}")
        lines += [f"  // @User: {row.user}", "--]]"]
        default = as_float32(row.to_target(row.default_si(), "applet"))
        lines.append(f'P.{row.name} = bind_add_param("{row.name}", {row.index}, '
                     f'{format_value(default)}, {format_value(lo)}, {format_value(hi)}, '
                     f'{"true" if lo_open else "false"})')
    lines.append(DOCS_END)
    return "\n".join(lines) + "\n"


def _split_applet(text: str, path: Path) -> tuple[str, str, str]:
    begin = text.find(DOCS_BEGIN)
    end = text.find(DOCS_END)
    if begin < 0 or end < begin:
        raise ExportError(f"{path} has no generated-parameter markers ({DOCS_BEGIN!r} ... {DOCS_END!r})")
    end_of_block = text.index("\n", end) + 1
    return text[:begin], text[begin:end_of_block], text[end_of_block:]


def applet_docs_in_sync(path=APPLET_PATH) -> bool:
    path = Path(path)
    _, block, _ = _split_applet(path.read_text(encoding="utf-8"), path)
    return block == generate_param_docs()


def sync_applet_docs(path=APPLET_PATH) -> bool:
    """Rewrite the generated parameter section of the applet; True if the file changed."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    head, block, tail = _split_applet(text, path)
    new = head + generate_param_docs() + tail
    if new == text:
        return False
    write_atomic(path, lambda tmp: Path(tmp).write_text(new, encoding="utf-8", newline="\n"))
    return True
