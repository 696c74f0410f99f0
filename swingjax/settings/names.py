"""The names a user types and what they set: sweepable names (SWEEPABLE: `kc` -> `damper.kc`, in
the unit the user types, with a default range), the named modes (MODES) and scenarios (SCENARIOS),
and NAME=VALUE settings -> dotted params.py leaves. No JAX; the range syntax and grids are
engine/grid.py's."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from swingjax.settings.members import check_members
from swingjax.settings.words import MODES, SCENARIOS, SettingsError  # noqa: F401  (re-exported)
from swingjax.sim.params import GROUPS, ParamError, Scenario, SimParams, field_meta


@dataclasses.dataclass(frozen=True)
class Sweepable:
    dotted: str            # the parameter leaf it sets
    unit: str              # the unit the user types
    default: str           # the default range, in the range syntax above
    scale: float = 1.0     # leaf value = user value * scale (w_init: Hz -> rad/s)
    also: tuple = ()       # other leaves that must carry the same value
    doc: str = ""


TWO_PI = 2.0 * math.pi

# Default ranges: where the paper's findings live, a little beyond (sources in params.py).
SWEEPABLE: dict[str, Sweepable] = {
    "kc": Sweepable("damper.kc", "rad/(m/s^2)", "0:0.6:7", doc="damper gain k_c"),
    "qw": Sweepable("observer.q_w", "rad^2/s^2", "log:1e-4:1e-1:7", doc="EKF process noise of omega"),
    "length": Sweepable("payload.cable_length_m", "m", "0.28,0.40,0.74,1.04,1.5",
                        doc="cable length L"),
    "mass": Sweepable("payload.mass_kg", "kg", "0.134,0.378,0.421,0.471,0.6", doc="payload mass m_L"),
    "rmeas": Sweepable("observer.r_meas", "N^2", "log:1:1000:7", doc="EKF measurement noise R_MEAS"),
    "inn_max": Sweepable("observer.inn_max_n", "N", "0.2:3.0:8", doc="EKF innovation clip INN_MAX"),
    "w_init": Sweepable("observer.w_init_rad_s", "Hz", "0.40:0.90:6", scale=TWO_PI,
                        doc="initial (or frozen) EKF frequency W_INIT"),
    "theta_max": Sweepable("damper.theta_max_rad", "rad", "0.05:0.5:6", doc="correction clip MAX_CORR_ANG"),
    "pred_time": Sweepable("damper.pred_time_s", "s", "0:0.5:6", doc="prediction lead PRED_TIME"),
    # The observer's m_Q is the vehicle mass the user configures: it follows the true mass.
    "vehicle_mass": Sweepable("airframe.mass_kg", "kg", "1.0:3.0:5", also=("observer.mass_kg",),
                              doc="vehicle mass m_Q (plant and observer)"),
    "vibration": Sweepable("sensors.vibration_rms_m_s2", "m/s^2", "0:8:5",
                           doc="broadband vibration level (raw RMS)"),
    "thrust_mismatch": Sweepable("sensors.thrust_mismatch", "-", "-0.2:0.2:5",
                                 doc="scale error of the observer's thrust model"),
    "input_tc": Sweepable("flight.input_tc_s", "s", "0.05:0.40:8", doc="ATC_INPUT_TC"),
    "ang_p": Sweepable("flight.ang_p", "1/s", "2:9:8", doc="ATC_ANG_RLL_P/PIT_P"),
    "pos_p": Sweepable("flight.pos_p", "1/s", "0.5:3.0:6", doc="PSC_POSXY_P"),
    "vel_p": Sweepable("flight.vel_p", "1/s", "1:6:6", doc="PSC_VELXY_P"),
    "fade_th": Sweepable("damper.fade_th_n", "N", "0,0.3,1.0", doc="fade threshold FADE_TH"),
    # Modes are traced numbers too, so one batch can compare them without recompiling.
    "corr_mode": Sweepable("flight.corr_mode", "enum", "0,1,2", doc="0 fork, 1 shaped, 2 desired"),
    "inject_accel": Sweepable("damper.inject_accel", "flag", "0,1", doc="1 = accel offset (Lua applet)"),
    "freq_online": Sweepable("observer.freq_online", "flag", "0,1", doc="0 = omega frozen at W_INIT"),
    "measured_force": Sweepable("damper.measured_force", "flag", "0,1",
                                doc="diagnostic: damper fed the measured F_dist, no EKF"),
    # Gain schedule: k_c held at G* m_Q / (m_L g) with m_L estimated from hover thrust.
    "kc_mode": Sweepable("damper.kc_mode", "enum", "0,1", doc="0 fixed k_c, 1 scheduled from the mass estimate"),
    "g_target": Sweepable("damper.g_target", "-", "0.2:0.5:4", doc="lean feedback G* the schedule holds"),
    # A payload dropped or picked up in flight, and when; a kick timed to follow it.
    "payload_change": Sweepable("scenario.payload_change", "enum", "0,1,2", doc="0 none, 1 drop, 2 pick-up"),
    "payload_change_s": Sweepable("scenario.payload_change_s", "s", "10:20:3", doc="time of the drop or pick-up"),
    "kick_time": Sweepable("scenario.kick_time_s", "s", "1:11:3", doc="start of the kick on the payload"),
    "mest_tau": Sweepable("damper.mest_tau_s", "s", "0,2,4", doc="mass estimate filter time constant"),
    "mest_settle": Sweepable("damper.mest_settle_n", "periods", "0,2,4",
                             doc="agreeing periods before the scheduled gain may rise (0: any time)"),
    # The other EKF noises: the fork's code defaults are ~1e-11, its authors flew ~1e-2.
    "q_d": Sweepable("observer.q_d", "N^2", "log:1e-11:1e-2:4", doc="EKF process noise of d"),
    "q_dd": Sweepable("observer.q_dd", "N^2/s^2", "log:1e-11:1e-2:4", doc="EKF process noise of d_dot"),
    "q_c": Sweepable("observer.q_c", "N^2", "log:1e-13:1e-2:4", doc="EKF process noise of c"),
    # Robustness gates of the fork's later versions (observer.py), off by default.
    "gate_energy": Sweepable("observer.gate_energy", "flag", "0,1", doc="energy reliability gate"),
    "en_on": Sweepable("observer.en_on_n", "N", "0.1:0.5:5", doc="energy gate ON threshold"),
    "en_off": Sweepable("observer.en_off_n", "N", "0.08:0.4:5", doc="energy gate OFF threshold"),
    "en_tau": Sweepable("observer.en_tau_s", "s", "1:8:4", doc="energy gate EMA time constant"),
    "gate_amp": Sweepable("observer.gate_amp", "flag", "0,1", doc="amplitude hold/reject"),
    "f_hold": Sweepable("observer.f_hold_n", "N", "0:0.5:6", doc="amplitude hold threshold F_HOLD"),
    "f_rej": Sweepable("observer.f_rej_n", "N", "2:10:5", doc="amplitude reject threshold F_REJ"),
    "gate_nis": Sweepable("observer.gate_nis", "flag", "0,1", doc="NIS-adaptive R and NIS reject"),
    "nis_max": Sweepable("observer.nis_max", "-", "1:16:5", doc="NIS above which R is scaled"),
    "rb_nis": Sweepable("observer.rb_nis", "-", "1.5:6:4", doc="NIS multiple above which the update is skipped"),
    "gate_nan": Sweepable("observer.gate_nan", "flag", "0,1", doc="NaN/Inf guard"),
    "shared_w": Sweepable("observer.shared_w", "flag", "0,1", doc="one omega for X and Y"),
}


def register(name: str, sweepable: Sweepable) -> None:
    """Add a sweepable name (e.g. the observer gates' thresholds) from the module that owns it."""
    SWEEPABLE[name] = sweepable


def valid_names() -> str:
    return ", ".join(sorted(SWEEPABLE))


def leaf_values(name: str, user_values) -> dict:
    """User values of one name -> {dotted leaf: leaf values} (unit scaling, tied leaves)."""
    sw = SWEEPABLE[name]
    v = np.asarray(user_values, dtype=np.float64) * sw.scale
    return {d: v for d in (sw.dotted,) + sw.also}


def user_value(name: str, params: SimParams):
    """The value of a sweepable name in a parameter pytree, in the user's unit."""
    sw = SWEEPABLE[name]
    group, _, leaf = sw.dotted.partition(".")
    return np.asarray(getattr(getattr(params, group), leaf), dtype=np.float64) / sw.scale


# ---------------------------------------------------------------- named modes, scenarios, fixed settings

def mode_setting(mode: str, choice: str) -> tuple[str, float]:
    dotted, choices = MODES[mode]
    return dotted, choices[choice]


def default_value(name: str) -> float:
    """SimParams()' value of a sweep name (in the unit the user types) or a dotted leaf (help texts)."""
    defaults = _defaults()
    if name in SWEEPABLE:
        return float(user_value(name, defaults))
    group, _, leaf = name.partition(".")
    return float(getattr(getattr(defaults, group), leaf))


@functools.cache
def _defaults() -> SimParams:
    return SimParams()


def unit(name: str) -> str:
    """The unit of a sweep name (SWEEPABLE) or a dotted leaf (params.py)."""
    return SWEEPABLE[name].unit if name in SWEEPABLE else field_meta(*name.split("."))["unit"]


def mode_default(mode: str) -> str:
    """The named mode SimParams() runs (freq_mode: online)."""
    dotted, choices = MODES[mode]
    return next(c for c, v in choices.items() if v == default_value(dotted))


# The evaluation window after control ON: the paper's 20 s, its 8 s for the zigzag path.
WINDOW_S = 20.0
SCENARIO_WINDOW_S = {"zigzag": 8.0}


def scenario_settings(name: str, control_on_s: float | None = None, where: str = "--scenario") -> dict:
    if name not in SCENARIOS:
        raise SettingsError(f"{where} {name!r}: expected one of {', '.join(SCENARIOS)}")
    out = dict(SCENARIOS[name])
    if name == "zigzag":
        on = float(Scenario().control_on_s if control_on_s is None else control_on_s)
        out["scenario.zigzag_start_s"] = on
    return out


def split_setting(text: str, where: str = "--set") -> tuple[str, float]:
    """`NAME=VALUE` -> (NAME, VALUE as a number), NAME not yet looked up."""
    name, eq, value = text.partition("=")
    if not eq:
        raise SettingsError(f"{where} {text}: expected NAME=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise SettingsError(f"{where} {text}: {value!r} is not a number") from None


def parse_setting(text: str, where: str = "--set") -> tuple[str, float]:
    """`NAME=VALUE` with NAME a sweepable short name or a dotted leaf ("damper.fade_th_n")."""
    name, v = split_setting(text, where)
    return _leaf(name, v, f"{where} {text}")


def _leaf(name: str, value: float, where: str) -> tuple[str, float]:
    if name in SWEEPABLE:
        return SWEEPABLE[name].dotted, value * SWEEPABLE[name].scale
    group, _, leaf = name.partition(".")
    if group not in GROUPS:
        raise SettingsError(f"{where}: unknown name {name!r}; use a sweepable name "
                        f"({valid_names()}) or group.field with group in {', '.join(GROUPS)}")
    return name, value


def _tied(dotted: str, value: float, where: str) -> dict:
    """{dotted: value} and the leaves tied to it (vehicle_mass: the observer's m_Q); a switch or an
    enumeration only with one of its members."""
    out = {dotted: value}
    for sw in SWEEPABLE.values():
        if sw.dotted == dotted:
            out.update({d: value for d in sw.also})
    for d, v in out.items():
        check_members(d, v, where)
    return out


def setting(name: str, value: float, where: str = "--set") -> dict:
    """One fixed setting (a sweepable name in its user unit, or a dotted leaf) -> {dotted: value},
    tied leaves included."""
    return _tied(*_leaf(name, float(value), where), where)


def fixed_settings(settings: list, where: str = "--set") -> dict:
    """Several NAME=VALUE settings -> {dotted: value}, tied leaves included (vehicle_mass)."""
    out = {}
    for text in settings:
        out.update(_tied(*parse_setting(text, where), f"{where} {text}"))
    return out


# Simulated time of one rollout: long enough for control ON at 5 s; an hour at most.
DURATION_RANGE_S = (5.0, 3600.0)
