"""Parameter pytrees: every physical constant with its unit, its source and its valid range.

Each group is a frozen dataclass registered as a JAX pytree whose leaves are all data (never
static), so any field can carry a batch axis in a sweep and changing a value never recompiles.
Field metadata (`unit`, `source`, `lo`, `hi`) is the single source of truth for validation,
for the sweep names and for the exported ArduPilot parameter documentation.

Sources named below:
  [AP]     ArduPilot Copter 4.x parameter defaults (DESIGN.md, "Reference numbers").
  [paper]  reference/swing-ekf-paper.tex (Taki & Umemoto).
  [fork]   the authors' onboard observer, KeitaTK/Ardupilot-UmemotoLab libraries/AP_Observer.
  [est]    engineering estimate for a 450 mm, 1.4 kg, Pixhawk-6C-class quad-X; see the comment.
  [cal]    calibrated once against the paper (only two such numbers exist; see README).

The model's fixed constants live here too: GRAVITY_M_S2 and the loop rates (PHYSICS_HZ,
CONTROL_HZ and their periods DT, DT_CTRL). This module imports no JAX (so the command line checks
its arguments in milliseconds): the groups are registered as JAX pytrees when JAX is imported,
before or after this module.
"""

from __future__ import annotations

import dataclasses
import importlib.abc
import importlib.util
import math
import sys
from typing import Any

import numpy as np


# Standard gravity [m/s^2], the value ArduPilot uses everywhere (AP_Math/definitions.h
# GRAVITY_MSS); the plant's MJCF, the flight stack and the analyses all take it from here.
GRAVITY_M_S2 = 9.80665

# Loop rates of the closed loop (rollout.py): the physics and the flight stack at ArduPilot
# Copter's main loop rate (SCHED_LOOP_RATE 400); the IMU sample reaches the observer and the
# damper at the authors' 100 Hz. Observer.dt_s must be DT_CTRL wherever the rollout runs it
# (validate); replay runs the observer alone at a log's rate.
PHYSICS_HZ = 400
CONTROL_HZ = 100
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
DT = 1.0 / PHYSICS_HZ
DT_CTRL = 1.0 / CONTROL_HZ


class ParamError(ValueError):
    """A parameter value is invalid; the message names the value and where it came from."""


def field(default: float, unit: str, source: str, lo: float | None = None,
          hi: float | None = None, lo_open: bool = False, doc: str = "") -> Any:
    """A pytree leaf with its unit, source and valid range [lo, hi] (lo exclusive if lo_open)."""
    meta = dict(unit=unit, source=source, lo=lo, hi=hi, lo_open=lo_open, doc=doc)
    return dataclasses.field(default=default, metadata=meta)


_UNREGISTERED: list = []


def pytree_dataclass(cls):
    """A frozen dataclass that is a JAX pytree (every field a leaf), registered once JAX is imported."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    if "jax" in sys.modules:
        sys.modules["jax"].tree_util.register_dataclass(cls)
    else:
        _UNREGISTERED.append(cls)
        if not any(isinstance(f, _RegisterWhenJaxLoads) for f in sys.meta_path):
            sys.meta_path.insert(0, _RegisterWhenJaxLoads())
    return cls


class _RegisterWhenJaxLoads(importlib.abc.MetaPathFinder):
    """Finds `jax` like the normal finders, and registers the waiting dataclasses right after its import."""

    def find_spec(self, name, path=None, target=None):
        if name != "jax":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            while _UNREGISTERED:
                module.tree_util.register_dataclass(_UNREGISTERED.pop(0))

        spec.loader.exec_module = exec_then_register
        return spec


def replace(obj, **changes):
    return dataclasses.replace(obj, **changes)


@pytree_dataclass
class Airframe:
    # Frame, mass and inertia of the paper's vehicle class (Table 2: 1.4 kg, Pixhawk 6C).
    mass_kg: float = field(1.4, "kg", "[paper] Table 2", lo=0.0, lo_open=True, hi=50.0)
    # A 450 mm quad: rotor axes 0.225 m from the centre (450 mm motor-to-motor diagonal).
    arm_m: float = field(0.225, "m", "[est] 450 mm diagonal", lo=0.05, hi=2.0)
    # Inertia of a 1.4 kg 450-class frame: ~0.35 kg of motors+props at 0.225 m, battery and
    # electronics near the centre; bench values for F450/S500 builds are 0.015-0.025 kg m^2.
    ixx_kgm2: float = field(0.0180, "kg m^2", "[est] 450-class frame", lo=0.0, lo_open=True)
    iyy_kgm2: float = field(0.0180, "kg m^2", "[est] 450-class frame", lo=0.0, lo_open=True)
    izz_kgm2: float = field(0.0320, "kg m^2", "[est] 450-class frame", lo=0.0, lo_open=True)
    # Thrust of one rotor at full actuator output: 10" props on 4S give 1.2-1.5 kgf; 13 N puts
    # the hover throttle with the 0.378 kg payload at ~0.34, next to MOT_THST_HOVER 0.35 [AP].
    rotor_thrust_max_n: float = field(13.0, "N", "[est] 10in prop, 4S", lo=0.0, lo_open=True)
    # Rotor drag torque per unit thrust (yaw reaction), typical k_m/k_f for 10" props.
    rotor_torque_coef_m: float = field(0.016, "m", "[est] k_m/k_f of 10in props", lo=0.0)
    # First-order motor+ESC lag; the paper: "several tens of milliseconds".
    motor_tau_s: float = field(0.040, "s", "[paper] II-B, 'several tens of ms'", lo=0.0, lo_open=True, hi=0.5)
    # True thrust curve of the rotors, thrust ~ (1-e) a + e a^2 in the actuator a; ArduPilot
    # linearises with MOT_THST_EXPO = 0.65, the real propeller is never exactly that.
    true_thrust_expo: float = field(0.70, "-", "[est] differs from MOT_THST_EXPO on purpose", lo=0.0, hi=1.0)
    # Hook (cable attachment) below the centre of gravity, and the IMU position (body FLU).
    hook_below_cg_m: float = field(0.05, "m", "[est] hook just below the CG", lo=0.0, hi=1.0)
    imu_x_m: float = field(0.0, "m", "[est] flight controller at the centre")
    imu_z_m: float = field(0.02, "m", "[est] flight controller on the top plate")
    # Quadratic drag F = -c |v| v. c = 0.5 rho Cd A; rho 1.2 kg/m^3. Vehicle: Cd A ~ 0.05 m^2
    # for a 450 frame with battery (flat-plate estimate) -> 0.03.
    drag_coef_ns2_m2: float = field(0.03, "N s^2/m^2", "[est] 0.5*1.2*Cd*A, Cd*A=0.05 m^2", lo=0.0)


@pytree_dataclass
class Payload:
    mass_kg: float = field(0.378, "kg", "[paper] Table 2", lo=0.0, lo_open=True, hi=20.0)
    cable_length_m: float = field(1.04, "m", "[paper] Table 2", lo=0.0, lo_open=True, hi=20.0)
    # Payload quadratic drag c = 0.5 rho Cd A: a 10 cm sphere-like load, Cd 0.5, rho 1.2 kg/m^3.
    # The physical estimate, not a calibration: the position loop alone already damps the swing
    # faster than the paper's 6.43 s, and drag only shortens tau (README "Calibration").
    drag_coef_ns2_m2: float = field(0.0024, "N s^2/m^2", "[est] 0.5*1.2*0.5*pi*0.05^2", lo=0.0)
    # The payload hangs in the rotors' wake: its drag acts on its velocity relative to air moving
    # down at this speed, F = -c |v - w| (v - w), w = (0, 0, -downwash). For a small swing
    # velocity v the horizontal part is -c w v: a linear damping c w (N s/m) on top of the
    # quadratic one, and c w^2 pushes the payload down. 0 = still air (the model until
    # results/passive_plateau; bit for bit). Momentum theory puts the hover induced velocity
    # at sqrt(T / (2 rho A)) = sqrt(17.4 / (2 * 1.2 * 0.203)) ~ 6 m/s for this quad (four 10"
    # rotors); a free wake a few rotor diameters below spreads and slows, so 2-8 m/s at 1 m.
    downwash_m_s: float = field(0.0, "m/s", "[est] 0 = still air; ~6 = momentum-theory v_h at hover", lo=0.0,
                                hi=20.0, doc="downward air speed at the payload (rotor wake) its drag is relative to")


@pytree_dataclass
class FlightStack:
    """ArduPilot Copter defaults (DESIGN.md). Units follow ArduPilot's SI equivalents."""
    ang_p: float = field(4.5, "1/s", "[AP] ATC_ANG_RLL_P/PIT_P", lo=0.0, lo_open=True, hi=20.0)
    ang_yaw_p: float = field(4.5, "1/s", "[AP] ATC_ANG_YAW_P", lo=0.0, hi=20.0)
    input_tc_s: float = field(0.15, "s", "[AP] ATC_INPUT_TC", lo=0.0, hi=1.0)
    # ATC_ACCEL_R_MAX / P_MAX 110000 cdeg/s^2, Y_MAX 27000 cdeg/s^2.
    accel_rp_max_rad_s2: float = field(math.radians(1100.0), "rad/s^2", "[AP] ATC_ACCEL_R_MAX", lo=0.0)
    accel_y_max_rad_s2: float = field(math.radians(270.0), "rad/s^2", "[AP] ATC_ACCEL_Y_MAX", lo=0.0)
    rate_rp_p: float = field(0.135, "1/(rad/s)", "[AP] ATC_RAT_RLL_P", lo=0.0)
    rate_rp_i: float = field(0.135, "1/rad", "[AP] ATC_RAT_RLL_I", lo=0.0)
    rate_rp_d: float = field(0.0036, "s/rad", "[AP] ATC_RAT_RLL_D", lo=0.0)
    rate_rp_imax: float = field(0.5, "-", "[AP] ATC_RAT_RLL_IMAX", lo=0.0)
    rate_filt_hz: float = field(20.0, "Hz", "[AP] ATC_RAT_*_FLTT/FLTD", lo=0.0, lo_open=True)
    rate_yaw_p: float = field(0.18, "1/(rad/s)", "[AP] ATC_RAT_YAW_P", lo=0.0)
    rate_yaw_i: float = field(0.018, "1/rad", "[AP] ATC_RAT_YAW_I", lo=0.0)
    rate_yaw_filt_hz: float = field(2.5, "Hz", "[AP] ATC_RAT_YAW_FLTE", lo=0.0, lo_open=True)
    angle_max_rad: float = field(math.radians(30.0), "rad", "[AP] ANGLE_MAX 3000 cdeg (issue: 30 deg)",
                                 lo=0.0, lo_open=True, hi=math.radians(80.0))
    pos_p: float = field(1.0, "1/s", "[AP] PSC_POSXY_P (the s1_* logs flew 20-25)", lo=0.0, hi=50.0)
    vel_p: float = field(2.0, "1/s", "[AP] PSC_VELXY_P", lo=0.0, hi=20.0)
    vel_i: float = field(1.0, "1/s^2", "[AP] PSC_VELXY_I", lo=0.0)
    vel_d: float = field(0.5, "-", "[AP] PSC_VELXY_D", lo=0.0)
    vel_imax_m_s2: float = field(10.0, "m/s^2", "[AP] PSC_VELXY_IMAX 1000 cm/s^2", lo=0.0)
    vel_filt_e_hz: float = field(5.0, "Hz", "[AP] PSC_VELXY_FLTE", lo=0.0, lo_open=True)
    vel_filt_d_hz: float = field(5.0, "Hz", "[AP] PSC_VELXY_FLTD", lo=0.0, lo_open=True)
    # How far the position and velocity the loops read lag the truth (MoCap -> companion -> EKF3);
    # 0 = truth. Not identified: an experiment's knob (results/damped_mechanism).
    nav_delay_s: float = field(0.0, "s", "[est] navigation latency, 0 = the true state", lo=0.0, hi=0.4)
    # Horizontal acceleration limit of the position-target shaping (PSC_ACC_XY? / WPNAV_ACCEL
    # 250 cm/s^2) and jerk limit (PSC_JERK_XY 5 m/s^3).
    shape_accel_xy_m_s2: float = field(2.5, "m/s^2", "[AP] WPNAV_ACCEL 250 cm/s^2", lo=0.0, lo_open=True)
    shape_jerk_xy_m_s3: float = field(5.0, "m/s^3", "[AP] PSC_JERK_XY", lo=0.0, lo_open=True)
    shape_vel_xy_m_s: float = field(5.0, "m/s", "[AP] WPNAV_SPEED 500 cm/s", lo=0.0, lo_open=True)
    # The position P is a sqrt_controller whose accel limit each mode sets with
    # set_correction_speed_accel_NE: Loiter LOIT_ACC_MAX, Auto/Guided WPNAV_ACCEL. Beyond
    # accel / pos_p^2 of error it softens, so a small limit makes a stiff POSXY_P soft.
    pos_corr_accel_m_s2: float = field(2.5, "m/s^2", "[AP] WPNAV_ACCEL 250 cm/s^2 (Loiter: LOIT_ACC_MAX)",
                                       lo=0.0, lo_open=True)
    posz_p: float = field(1.0, "1/s", "[AP] PSC_POSZ_P", lo=0.0)
    velz_p: float = field(5.0, "1/s", "[AP] PSC_VELZ_P", lo=0.0)
    accz_p: float = field(0.5, "thr/(1000 cm/s^2)", "[AP] PSC_ACCZ_P", lo=0.0)
    accz_i: float = field(1.0, "thr/(1000 cm/s)", "[AP] PSC_ACCZ_I", lo=0.0)
    accz_imax: float = field(800.0, "thr/1000", "[AP] PSC_ACCZ_IMAX", lo=0.0)
    accz_filt_hz: float = field(20.0, "Hz", "[AP] PSC_ACCZ_FLTE", lo=0.0, lo_open=True)
    # Where the damper's correction quaternion enters (flight.CORR_*): 0 the authors' fork
    # (left-multiplied into the attitude target every loop, before input shaping), 1 into the
    # shaped target seen by the angle P only, 2 added to the euler target before shaping.
    corr_mode: float = field(0.0, "enum", "[fork] AC_AttitudeControl::update_attitude_target", lo=0.0, hi=2.0)
    # 1: a second ATC_INPUT_TC stage on the shaped target rate (as lean_loop.py models it);
    # 0: ArduPilot's input_shaping_angle, whose target rate is the sqrt law on the
    # angle error itself, only its change limited to ATC_ACCEL_*_MAX (AC_AttitudeControl.cpp).
    shaping_rate_stage: float = field(1.0, "flag", "0 = [AP] AC_AttitudeControl::input_shaping_angle",
                                      lo=0.0, hi=1.0)
    thst_expo: float = field(0.65, "-", "[AP] MOT_THST_EXPO", lo=-1.0, hi=1.0)
    spin_min: float = field(0.15, "-", "[AP] MOT_SPIN_MIN", lo=0.0, hi=0.5)
    spin_max: float = field(0.95, "-", "[AP] MOT_SPIN_MAX", lo=0.5, hi=1.0)


@pytree_dataclass
class Sensors:
    accel_filt_hz: float = field(20.0, "Hz", "[AP] INS_ACCEL_FILTER", lo=0.0, lo_open=True, hi=200.0)
    gyro_filt_hz: float = field(20.0, "Hz", "[AP] INS_GYRO_FILTER", lo=0.0, lo_open=True, hi=200.0)
    # Motor-vibration noise level on the raw accelerometer (RMS of the broadband part; the
    # rotor tones carry the same RMS again). Set once [cal] from the EKF convergence time at
    # L = 1.04 m (paper 8.24 s); see README "Calibration".
    vibration_rms_m_s2: float = field(3.2, "m/s^2", "[cal] EKF convergence at L=1.04 m", lo=0.0, hi=100.0)
    # Rotor rotation rate at hover of a 10" prop (~5000 rpm), where the vibration tones sit.
    rotor_freq_hz: float = field(85.0, "Hz", "[est] 10in prop at hover", lo=1.0, hi=199.0)
    # Shaped accelerometer noise per body axis (FRD), added to the raw specific force before
    # INS_ACCEL_FILTER; all 0 (off) by default, set from hover logs by `swingjax identify`.
    white_x_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="white noise RMS per 400 Hz sample, x")
    white_y_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="white noise RMS per 400 Hz sample, y")
    white_z_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="white noise RMS per 400 Hz sample, z")
    tone_x_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0,
                               doc="rotor tones at rotor_freq_hz (and half as much at twice it), x; as vibration_rms")
    tone_y_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="rotor tones, y")
    tone_z_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="rotor tones, z")
    lowfreq_x_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0,
                                  doc="RMS of a first-order low-pass noise (corner lowfreq_corner_hz), x")
    lowfreq_y_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="low-pass noise RMS, y")
    lowfreq_z_m_s2: float = field(0.0, "m/s^2", "[est] off", lo=0.0, hi=100.0, doc="low-pass noise RMS, z")
    lowfreq_corner_hz: float = field(1.0, "Hz", "[est] the swing band's upper edge", lo=0.01, hi=50.0)
    # Relative error of the observer's thrust scale against the true rotor curve.
    thrust_mismatch: float = field(0.0, "-", "[est] 0 = the least-squares fit of the true curve", lo=-0.5, hi=0.5)


@pytree_dataclass
class Observer:
    """The periodic-disturbance EKF. Defaults are the authors' onboard values [fork]."""
    # Upper ends of the ranges here are what one exported parameter file may carry (export.py
    # takes its ranges from these fields, so simulate, sweep and export accept the same values):
    # a process noise of 1 per 100 Hz step is already white noise on the state.
    q_d: float = field(9.5367432e-12, "N^2", "[fork] EKF_Q_D", lo=0.0, hi=1.0)
    q_dd: float = field(2.3841858e-11, "N^2/s^2", "[fork] EKF_Q_DD", lo=0.0, hi=1.0)
    q_c: float = field(4.7683716e-13, "N^2", "[fork] EKF_Q_C", lo=0.0, hi=1.0)
    q_w: float = field(0.0005, "rad^2/s^2", "[fork] EKF_Q_W, [paper] Table 4", lo=0.0, hi=1.0)
    # 1e-4..1000: the fork's documented range of EKF_R_MEAS (docs/research-notes.md A.2).
    r_meas: float = field(46.0, "N^2", "[fork] EKF_R_MEAS", lo=1e-4, hi=1000.0)
    # 0.1-3 Hz: the swing of cables from 25 m down to 3 cm.
    w_init_rad_s: float = field(3.7699, "rad/s", "[fork] EKF_W_INIT (0.6 Hz)", lo=2 * math.pi * 0.1, hi=2 * math.pi * 3.0)
    w_min_rad_s: float = field(2.1991, "rad/s", "[fork] EKF_W_MIN (0.35 Hz)", lo=2 * math.pi * 0.1, hi=2 * math.pi * 3.0)
    w_max_rad_s: float = field(5.7180, "rad/s", "[fork] EKF_W_MAX (0.91 Hz)", lo=2 * math.pi * 0.1, hi=2 * math.pi * 3.0)
    inn_max_n: float = field(0.70, "N", "[fork] EKF_INN_MAX", lo=0.0, lo_open=True, hi=100.0)
    p0: float = field(10.0, "-", "[fork] P0 = 10 I", lo=0.0, lo_open=True, hi=1000.0)
    # Below this oscillation amplitude sqrt(d^2+(d_dot/w)^2) omega is not observable: freeze it.
    amp_freeze_n: float = field(0.05, "N", "[paper] II-C 'freezing the state update'", lo=0.0, hi=100.0)
    # 1 = omega estimated online, 0 = omega frozen at w_init (paper's gain-damping experiment).
    freq_online: float = field(1.0, "flag", "[paper] III-C/III-D", lo=0.0, hi=1.0)
    # Vehicle mass and thrust curve the observer believes in: T = (k_scale u + k_offset) g.
    mass_kg: float = field(1.4, "kg", "[paper] vehicle mass m_Q", lo=0.0, lo_open=True, hi=50.0)
    k_scale_kg: float = field(float("nan"), "kg", "least-squares fit of the true curve (see sensors)",
                              lo=0.0, hi=100.0)
    k_offset_kg: float = field(float("nan"), "kg", "least-squares fit of the true curve (see sensors)",
                               lo=-100.0, hi=100.0)
    g_m_s2: float = field(9.7985, "m/s^2", "[fork] local g in the thrust model", lo=9.0, hi=10.5)
    # The rollout's control period (validate refuses another); replay sets a log's interval.
    dt_s: float = field(DT_CTRL, "s", "[paper] 100 Hz observer", lo=0.0, lo_open=True, hi=0.1)
    # Robustness gates of the fork's gated version (AP_Observer.cpp with EKF_EN_GAT..EKF_RB_NIS;
    # docs/research-notes.md A.1b, A.5 section 5; swingjax/sim/observer.py says what each does).
    # Each is a 0/1 flag, OFF by default (off = the paper's EKF, bit for bit); the fork's code
    # defaults are on for gate_energy, gate_amp and gate_nis. Thresholds are the fork's defaults.
    gate_energy: float = field(0.0, "flag", "[fork] EKF_EN_GAT (code default 1)", lo=0.0, hi=1.0,
                               doc="energy reliability gate: band power below EN_OFF freezes omega, injects z = 0")
    en_on_n: float = field(0.20, "N", "[fork] EKF_EN_ON", lo=0.0, hi=5.0,
                           doc="band RMS at which the energy gate opens")
    en_off_n: float = field(0.16, "N", "[fork] EKF_EN_OFF (used as min(EN_OFF, EN_ON))", lo=0.0, hi=5.0,
                            doc="band RMS at which the energy gate closes")
    en_tau_s: float = field(4.0, "s", "[fork] EKF_EN_TAU (2.0 in other versions)", lo=0.1, hi=20.0,
                            doc="time constant of the EMA of the band power")
    en_fast_hz: float = field(0.80, "Hz", "[fork] AP_Observer::init, LPF2p hard-coded", lo=0.0, lo_open=True, hi=4.0,
                              doc="upper edge: the band is LPF2p(fast) - LPF2p(slow) of z")
    en_slow_hz: float = field(0.25, "Hz", "[fork] AP_Observer::init, LPF2p hard-coded", lo=0.0, lo_open=True, hi=4.0,
                              doc="lower edge of the energy band")
    gate_amp: float = field(0.0, "flag", "[fork] EKF_FHOLD/EKF_FREJ branches (always on there)", lo=0.0, hi=1.0,
                            doc="amplitude hold (|z| <= F_HOLD) and reject (|z| >= F_REJ)")
    f_hold_n: float = field(0.10, "N", "[fork] EKF_FHOLD (worklog 2026-04-14; 0.0 before)", lo=0.0, hi=20.0,
                            doc="|z| at or below this freezes omega and injects z = 0")
    f_rej_n: float = field(5.0, "N", "[fork] EKF_FREJ (used as max(F_REJ, F_HOLD + 1e-3))", lo=0.0, hi=50.0,
                           doc="|z| at or above this skips the update (predict only)")
    gate_nis: float = field(0.0, "flag", "[fork] EKF_RB_EN (code default 1)", lo=0.0, hi=1.0,
                            doc="NIS-adaptive R and NIS reject (the innovation clip is always on here)")
    nis_max: float = field(4.0, "-", "[fork] EKF_NIS_MAX", lo=0.1, hi=100.0,
                           doc="NIS r^2/S above which R is scaled by clamp(NIS/NIS_MAX, 1, 50)")
    rb_nis: float = field(3.0, "-", "[fork] EKF_RB_NIS", lo=1.0, hi=20.0,
                          doc="NIS above NIS_MAX * RB_NIS skips the update")
    gate_nan: float = field(0.0, "flag", "[fork] NaN guard (README 4.3; always on there)", lo=0.0, hi=1.0,
                            doc="non-finite state: keep omega, reset d, d_dot, c to 0 and P to P0 I")
    shared_w: float = field(0.0, "flag", "[fork] README 5 'XY frequency fusion' (older code); design: observer.py",
                            lo=0.0, hi=1.0,
                            doc="one omega for X and Y; an axis with |innovation| > INN_MAX is left out")
    # Which observer feeds the damper: 0 the EKF above (the paper), 1 the authors' earlier
    # fixed-frequency recursive least squares (swingjax/sim/rls_observer.py), the firmware of the
    # January 2026 MoCap gain sweeps (docs/research-notes.md, "RLS-era AP_Observer"). Both run in
    # the rollout and a jnp.where picks one, so kind is a traced leaf like any other. The RLS era
    # had no output fade (set damper.fade_th_n = 0 to fly it so) and applied the correction once
    # after the input shaping (flight.corr_mode = 1).
    kind: float = field(0.0, "enum", "0 EKF ([paper]), 1 RLS ([fork] AP_Observer, January 2026)", lo=0.0, hi=1.0,
                        doc="0 = the EKF, 1 = the fixed-frequency RLS fit A sin(wt) + B cos(wt) + C")
    # RLS fit per body axis of F = A sin(w t) + B cos(w t) + C. Its PRED_TIME look-ahead is
    # damper.pred_time_s (one OBS_PRED_TIME on the vehicle in both eras; RLS-era code default
    # 0.01 s, the 2026-01-15 script 0.00 s).
    rls_lambda: float = field(0.98, "-", "[fork] OBS_RLS_LAMBDA code default (scripts: 0.988 2025-10, 0.99 2026-01-15)",
                              lo=0.9, hi=0.9999,
                              doc="forgetting factor per 100 Hz sample; memory ~ dt/(1 - lambda)")
    rls_cov_init: float = field(100.0, "N^2", "[fork] OBS_RLS_COV_INIT (code and scripts)", lo=0.001, hi=1000.0,
                                doc="initial diagonal of the RLS covariance P")
    # The flights' value is not recorded: the code default 0.6 Hz is what the 2026-01-15 telemetry
    # shows in use; the scripts set sqrt(g/L)/(2 pi) of their cable (0.74 m then, 1.04 m from 01-19).
    rls_freq_hz: float = field(0.6, "Hz", "[fork] OBS_DIST_FREQ (documented 0.35-0.91 Hz)", lo=0.1, hi=3.0,
                               doc="the fixed swing frequency w/(2 pi) of the fit")
    # LowPassFilter2p at 100 Hz on the measured force: applied in the 2025-10 code at 20 Hz,
    # bypassed ("フィルタ適用（無効化）") in every stored version from January 2026.
    rls_filt_cutoff_hz: float = field(0.0, "Hz", "[fork] OBS_FILT_CUTOFF 20 Hz (bypassed in code from 2026-01)",
                                      lo=0.0, hi=45.0,
                                      doc="low-pass of the measured force before the fit; 0 = none, as flown")
    # The correction is zero while |predicted force| of all three axes (Z: about the payload's
    # weight in flight, so it never gates then) is below this: 0.2 N in the mid-January header,
    # 0.0 in the headers of 2026-01-27 on.
    rls_force_th_n: float = field(0.2, "N", "[fork] FORCE_THRESHOLD (AP_Observer.h, RLS era)", lo=0.0, hi=10.0,
                                  doc="deadband on the norm of the predicted 3-axis force")


@pytree_dataclass
class Damper:
    kc: float = field(0.0, "rad/(m/s^2)", "[paper] k_c; 0 = passive vehicle", lo=0.0, hi=5.0)
    theta_max_rad: float = field(0.5, "rad", "[fork] MAX_CORR_ANG, [paper] Table 2", lo=0.0, lo_open=True, hi=1.0)
    pred_time_s: float = field(0.0, "s", "[fork] PRED_TIME", lo=-1.0, hi=1.0)
    fade_th_n: float = field(1.0, "N", "[fork] FADE_TH", lo=0.0, hi=100.0)
    fade_dly_s: float = field(2.0, "s", "[fork] FADE_DLY", lo=0.0, hi=60.0)
    fade_in_s: float = field(0.1, "s", "[fork] FADE_IN_T", lo=0.0, lo_open=True, hi=10.0)
    fade_out_s: float = field(1.0, "s", "[fork] FADE_OUT_T", lo=0.0, lo_open=True, hi=10.0)
    # 0 = correction quaternion into the attitude target (the authors' fork); 1 = feed-forward
    # acceleration g tan(angle) through the position controller (a stock-ArduPilot Lua applet).
    inject_accel: float = field(0.0, "flag", "see flight.py", lo=0.0, hi=1.0)
    # Diagnostic, not the paper's method: 1 feeds the damper the measured body-frame disturbance
    # F_dist itself (no EKF, no PRED_TIME lead), to tell the estimator's part from the loop's.
    measured_force: float = field(0.0, "flag", "diagnostic (docs/findings.md)", lo=0.0, hi=1.0)
    # Gain schedule (beyond the paper): hold the lean feedback G = k_c m_L g / m_Q at
    # g_target with m_L estimated from hover thrust (swingjax/sim/mass_estimate.py). 0 = fixed k_c
    # (the paper, bit for bit); 1 = k_c = clip(g_target m_Q / (m_L g), kc_min, kc_max), rate
    # limited, rising only once the estimate has settled; until a payload is detected the gain
    # is clip(kc, kc_min, kc_max).
    kc_mode: float = field(0.0, "enum", "issue 18: 0 fixed, 1 scheduled", lo=0.0, hi=1.0)
    # studies/lean_feedback: damping best at G 0.26-0.42 (correction before input shaping); 0.34 its middle.
    g_target: float = field(0.34, "-", "studies/lean_feedback optimum G 0.26-0.42", lo=0.0, hi=2.0)
    kc_min: float = field(0.0, "rad/(m/s^2)", "[est] lower clip of the scheduled k_c", lo=0.0, hi=5.0)
    kc_max: float = field(0.6, "rad/(m/s^2)", "[paper] III-D's largest k_c", lo=0.0, hi=5.0)
    kc_rate: float = field(0.1, "rad/(m/s^2)/s", "[est] 0 -> 0.3 in 3 s, slower than the swing", lo=0.0,
                           lo_open=True, hi=10.0)
    # Mass estimate gates and filter (mass_estimate.py says what each does).
    mest_tau_s: float = field(2.0, "s", "[est] about one swing period at L ~ 1 m", lo=0.0, hi=60.0)
    mest_thr_min: float = field(0.2, "-", "[est] below ArduPilot's hover band (MOT_THST_HOVER 0.2-0.8)",
                                lo=0.0, hi=1.0)
    mest_tilt_max_rad: float = field(0.35, "rad", "[est] 20 deg", lo=0.0, lo_open=True, hi=1.5)
    mest_acc_max_m_s2: float = field(0.5, "m/s^2", "[est] 5% of g on the period mean", lo=0.0, lo_open=True,
                                     hi=20.0)
    mest_lift_kg: float = field(0.05, "kg", "[est] below: no payload hanging (resting or none)", lo=0.0, hi=20.0)
    mest_stale_s: float = field(0.05, "s", "[est] five 100 Hz samples", lo=0.0, hi=10.0)
    # Settled estimate (damper.schedule_step): an accepted period agrees when its mass is within
    # mest_settle_kg + mest_settle_rel m_est of the estimate before it; after mest_settle_n such
    # periods in a row the estimate is settled and the scheduled gain goes to its target; until then
    # it may only fall (0: always settled).
    mest_settle_kg: float = field(0.02, "kg", "[est] 4x the logs' payload-off spread between flights 0.005 kg",
                                  lo=0.0, hi=20.0)
    mest_settle_rel: float = field(0.1, "-", "[est] the 10 % the estimate's settling is measured in",
                                   lo=0.0, hi=10.0)
    mest_settle_n: float = field(2.0, "periods", "[est] two swing periods, ~3 s at L ~ 1 m", lo=0.0, hi=100.0)


@pytree_dataclass
class Scenario:
    """Hover at 1 m, an X-axis excitation, the correction switched on at `control_on_s`."""
    duration_s: float = field(30.0, "s", "-", lo=0.0, lo_open=True)
    hover_alt_m: float = field(1.0, "m", "[paper] III-F target altitude", lo=0.1)
    # Excitation: a horizontal force pulse on the payload, standing in for the paper's
    # "manual X-axis excitation" (the pilot rocks the vehicle; what matters is the swing it leaves).
    kick_time_s: float = field(1.0, "s", "-", lo=0.0)
    kick_duration_s: float = field(0.4, "s", "-", lo=0.0, lo_open=True)
    kick_force_n: float = field(1.2, "N", "~10 deg swing at L=1.04 m, m_L=0.378 kg", lo=-50.0, hi=50.0)
    kick_heading_rad: float = field(0.0, "rad", "0 = +X (North)")
    control_on_s: float = field(5.0, "s", "[paper] 'control ON'", lo=0.0)
    # Path: 0 = hover at the origin; 1 = the paper's triangular-wave ("zigzag") waypoint path of
    # III-F: the position target jumps from vertex to vertex, North +-amp, East + step at each
    # reversal, the next jump once the vehicle is within the arrival radius and has dwelt there.
    path: float = field(0.0, "enum", "0 hover, 1 zigzag ([paper] III-F), 2 pump-then-release (MoCap flights)",
                        lo=0.0, hi=2.0)
    zigzag_start_s: float = field(5.0, "s", "-", lo=0.0)
    zigzag_amp_m: float = field(0.4, "m", "[paper] III-F North amplitude +-0.4 m", lo=0.0, hi=10.0)
    zigzag_east_step_m: float = field(0.1, "m", "[paper] III-F East step 0.1 m", lo=-10.0, hi=10.0)
    zigzag_reversals: float = field(6.0, "-", "[paper] III-F 6 reversals", lo=1.0, hi=100.0)
    zigzag_dwell_s: float = field(0.8, "s", "[paper] III-F vertex dwell 0.8 s", lo=0.0, hi=60.0)
    arrival_radius_m: float = field(0.10, "m", "[est] a waypoint counts as reached", lo=0.0, lo_open=True)
    # Pump-then-release (path 2): how the authors' pilot excites the swing in the MoCap flights
    # (flightdata/README: the vehicle moved in x until d_rel reaches 0.6-0.8 m, then let go).
    pump_start_s: float = field(2.0, "s", "-", lo=0.0)
    pump_amp_m: float = field(0.5, "m", "[est] the pilot's +-x excursion", lo=0.0, hi=5.0)
    # pi/2: the target steps against the swing's velocity, so the pivot accelerates against it
    # and every half cycle adds energy (DESIGN physics notes); reaches 0.7 m in ~5 s at L = 1 m.
    pump_phase_rad: float = field(1.5708, "rad", "[est] lead of the pilot's motion on the swing", lo=-3.1416, hi=3.1416)
    release_amp_m: float = field(0.7, "m", "[flight] d_rel,x at release, 0.6-0.8 m", lo=0.0, lo_open=True, hi=5.0)
    pump_max_s: float = field(60.0, "s", "let go after this long whatever the swing", lo=0.0, lo_open=True)
    pump_force_n: float = field(0.0, "N", "0 = the vehicle pumps; > 0 a force on the payload does", lo=0.0, hi=20.0)
    pump_force_after_s: float = field(0.0, "s", "the force takes over from the vehicle this far into the pump", lo=0.0)
    # A payload dropped or picked up in flight: 1 = payload.mass_kg is released at
    # payload_change_s; 2 = the cable end hangs at no weight until then and takes payload.mass_kg
    # there, swinging however the empty cable was (a hook that takes the load, not a lift-off
    # from the ground). "No payload" is plant.PAYLOAD_NONE_KG; the payload's drag, kick and push
    # act only while it hangs. The flight stack's hover throttle is the one before the change.
    payload_change: float = field(0.0, "enum", "issue 18: 0 none, 1 drop, 2 pick-up", lo=0.0, hi=2.0)
    payload_change_s: float = field(15.0, "s", "-", lo=0.0)


@pytree_dataclass
class SimParams:
    airframe: Airframe = dataclasses.field(default_factory=Airframe)
    payload: Payload = dataclasses.field(default_factory=Payload)
    flight: FlightStack = dataclasses.field(default_factory=FlightStack)
    sensors: Sensors = dataclasses.field(default_factory=Sensors)
    observer: Observer = dataclasses.field(default_factory=Observer)
    damper: Damper = dataclasses.field(default_factory=Damper)
    scenario: Scenario = dataclasses.field(default_factory=Scenario)


GROUPS = ("airframe", "payload", "flight", "sensors", "observer", "damper", "scenario")


def field_meta(group: str, name: str) -> dict:
    cls = type(getattr(SimParams(), group))
    for f in dataclasses.fields(cls):
        if f.name == name:
            return dict(f.metadata)
    raise KeyError(f"{group}.{name}")


def out_of_range(value: float, meta: dict) -> str:
    """'' if one number is inside a field's range (`field_meta`), else why not, worded to follow
    the value in a note or message. For readers of foreign values (a log's PARM, a profile's
    ArduPilot table) that report rather than raise; `validate` raises on whole pytrees."""
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = meta.get("unit", "")
    if not math.isfinite(value):
        return "not a finite number"
    if lo is not None and (value <= lo if meta.get("lo_open") else value < lo):
        return f"below the model's range ({'>' if meta.get('lo_open') else '>='} {lo:g} {unit})"
    if hi is not None and value > hi:
        return f"above the model's range (<= {hi:g} {unit})"
    return ""


def iter_leaves(params: SimParams):
    """Yield (group, name, value, metadata) for every leaf."""
    for group in GROUPS:
        sub = getattr(params, group)
        for f in dataclasses.fields(sub):
            yield group, f.name, getattr(sub, f.name), f.metadata


def validate(params: SimParams, where: str = "parameters") -> None:
    """Refuse NaN and out-of-range values before any compile; one precise message."""
    for group, name, value, meta in iter_leaves(params):
        _validate_leaf(group, name, value, meta, where)
    o = params.observer
    if (np.asarray(o.w_min_rad_s) >= np.asarray(o.w_max_rad_s)).any():
        raise ParamError(f"observer.w_min_rad_s = {_fmt(o.w_min_rad_s)} must be below "
                         f"observer.w_max_rad_s = {_fmt(o.w_max_rad_s)} ({where})")
    d = params.damper
    if (np.asarray(d.kc_min) > np.asarray(d.kc_max)).any():
        raise ParamError(f"damper.kc_min = {_fmt(d.kc_min)} must not exceed damper.kc_max = {_fmt(d.kc_max)} ({where})")
    f = params.flight
    if (np.asarray(f.spin_min) >= np.asarray(f.spin_max)).any():
        raise ParamError(f"flight.spin_min must be below flight.spin_max ({where})")
    _check_control_period(o.dt_s, where)


def _check_control_period(dt_s, where):
    dt = np.asarray(dt_s, dtype=np.float64)
    if (np.abs(dt - DT_CTRL) > 1e-6 * DT_CTRL).any():
        raise ParamError(f"observer.dt_s = {_fmt(dt)} s must be the rollout's control period "
                         f"1/{CONTROL_HZ} Hz = {DT_CTRL:g} s: the rollout steps the observer at that rate ({where})")


def _validate_leaf(group, name, value, meta, where):
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParamError(f"{group}.{name} = {value!r} is not a number ({where})") from None
    if name in ("k_scale_kg", "k_offset_kg") and np.isnan(arr).all():
        return  # NaN = use the fit of the true thrust curve (sensors.thrust_model)
    if not np.isfinite(arr).all():
        raise ParamError(f"{group}.{name} = {_fmt(arr)} is not a finite number ({where})")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = meta.get("unit", "")
    if lo is not None:
        bad = (arr <= lo) if meta.get("lo_open") else (arr < lo)
        if bad.any():
            op = ">" if meta.get("lo_open") else ">="
            raise ParamError(f"{group}.{name} = {_fmt(arr[bad])} {unit} must be {op} {lo:g} ({where})")
    if hi is not None and (arr > hi).any():
        raise ParamError(f"{group}.{name} = {_fmt(arr[arr > hi])} {unit} must be <= {hi:g} ({where})")


def _fmt(arr) -> str:
    arr = np.ravel(np.asarray(arr))
    return f"{arr[0]:g}" if arr.size == 1 else "[" + ", ".join(f"{v:g}" for v in arr[:4]) + (", ...]" if arr.size > 4 else "]")


def with_values(params: SimParams, values: dict, where: str | dict = "parameters") -> SimParams:
    """Set leaves by dotted name ("payload.cable_length_m"), then validate the result.

    `where` names the source of the values for error messages: one string, or a dict from
    dotted name to its source (e.g. the command-line flag that gave it).
    """
    changes: dict = {}
    for dotted, value in values.items():
        source = where.get(dotted, "parameters") if isinstance(where, dict) else where
        group, _, name = dotted.partition(".")
        if group not in GROUPS or name not in {f.name for f in dataclasses.fields(getattr(params, group))}:
            raise ParamError(f"unknown parameter {dotted!r} ({source})")
        _check_leaf(dotted, value, field_meta(group, name), source)
        if dotted == "observer.dt_s":
            _check_control_period(value, source)
        changes.setdefault(group, {})[name] = value
    for group, kv in changes.items():
        params = replace(params, **{group: replace(getattr(params, group), **kv)})
    validate(params, where if isinstance(where, str) else "combined values")
    return params


def check_leaf(dotted: str, value, where: str = "parameters") -> None:
    """Refuse one leaf's value outside its field's range, without the checks across fields."""
    group, _, name = dotted.partition(".")
    _check_leaf(dotted, value, field_meta(group, name), where)


def _check_leaf(dotted, value, meta, source):
    group, _, name = dotted.partition(".")
    one = SimParams()
    sub = replace(getattr(one, group), **{name: value})
    for g, n, v, m in iter_leaves(replace(one, **{group: sub})):
        if g == group and n == name:
            _validate_leaf(g, n, v, m, source)
