"""The serial baseline of `swingjax bench`: the closed loop a user would otherwise write.

Classic `mujoco.mj_step` on the same MJCF (`plant.classic_model`), with the same 400 Hz flight
stack, IMU model, 100 Hz EKF and damper as swingjax/sim/rollout.py, ported to float64
Python/numpy and run one rollout after another (`run`, `steps_per_second`). Every section
ports the JAX module it names, in the same order; read those for sources and reasons. Timing
details and what differs on purpose (float64, numpy's random draws): docs/models.md,
"engine/baseline.py".
"""

from __future__ import annotations

import dataclasses
import math
import time

import mujoco
import numpy as np

from swingjax.sim import ap_math, flight, plant, rollout
from swingjax.sim.params import (DT, DT_CTRL, Damper, FlightStack, GRAVITY_M_S2, GROUPS, Observer, PHYSICS_HZ,
                                 ParamError, SUBSTEPS, Sensors, SimParams, validate)


# The flight stack's fixed constants, taken from flight.py (one source of truth) as floats.
ROLL_FACTOR = tuple(float(v) for v in np.asarray(flight.ROLL_FACTOR))
PITCH_FACTOR = tuple(float(v) for v in np.asarray(flight.PITCH_FACTOR))
YAW_FACTOR = tuple(float(v) for v in np.asarray(flight.YAW_FACTOR))
ACCEL_RP_CTRL_MIN = float(flight.ACCEL_RP_CTRL_MIN)
ACCEL_RP_CTRL_MAX = float(flight.ACCEL_RP_CTRL_MAX)
ACCEL_Y_CTRL_MIN = float(flight.ACCEL_Y_CTRL_MIN)
ACCEL_Y_CTRL_MAX = float(flight.ACCEL_Y_CTRL_MAX)
OMEGA_FLOOR = 1e-3  # rad/s, observer._OMEGA_FLOOR: the fork's guard in the amplitude
H = np.array([1.0, 0.0, 1.0, 0.0])  # the EKF's measurement row, z = d + c


# ---------------------------------------------------------------------------------------------
# parameters: concrete floats


def _floats(group, where: str):
    """The same dataclass with every leaf a Python float (the baseline runs one rollout)."""
    values = {}
    for f in dataclasses.fields(group):
        v = getattr(group, f.name)
        try:
            values[f.name] = float(v)
        except (TypeError, ValueError):
            raise ParamError(f"{where}.{f.name} has shape {np.shape(v)}: the serial baseline "
                               "runs one rollout at a time and needs one number") from None
    return dataclasses.replace(group, **values)


def _concrete(params: SimParams) -> SimParams:
    params = SimParams(**{g: _floats(getattr(params, g), g) for g in GROUPS})
    validate(params, "baseline parameters")
    return params


# ---------------------------------------------------------------------------------------------
# small scalar helpers (jnp semantics: clip = min(max(x, lo), hi), sign(0) = 0)


def _clip(x, lo, hi):
    # min(max(x, lo), hi) for lo <= hi (every call here), without two builtin calls.
    return lo if x < lo else (hi if x > hi else x)


def _sign(x):
    return (x > 0.0) - (x < 0.0)


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q):
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_rotate(q, v):
    w, x, y, z = q
    vx, vy, vz = v
    return ((1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - w * z) * vy + 2 * (x * z + w * y) * vz,
            2 * (x * y + w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - w * x) * vz,
            2 * (x * z - w * y) * vx + 2 * (y * z + w * x) * vy + (1 - 2 * (x * x + y * y)) * vz)


def quat_from_euler(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_euler(q):
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(_clip(2 * (w * y - z * x), -1.0, 1.0)),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def quat_from_rotvec(v):
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    k = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), v[0] * k, v[1] * k, v[2] * k)


def quat_to_rotvec(q):
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    s = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    k = 2.0 if s < 1e-6 else 2.0 * math.atan2(s, q[0]) / s
    return (q[1] * k, q[2] * k, q[3] * k)


def tilt_cos(q):
    return 1 - 2 * (q[1] * q[1] + q[2] * q[2])


# ---------------------------------------------------------------------------------------------
# flight stack (flight.py)


def sqrt_controller(error, p, lim, dt):
    if lim <= 0.0:
        out = error * p
    elif p > 0.0:
        linear_dist = lim / (p * p)
        if abs(error) > linear_dist:
            out = _sign(error) * math.sqrt(max(2.0 * lim * (abs(error) - 0.5 * linear_dist), 0.0))
        else:
            out = error * p
    else:
        out = _sign(error) * math.sqrt(2.0 * lim * abs(error))
    bound = abs(error) / dt
    return _clip(out, -bound, bound)


def lowpass_alpha(cutoff_hz, dt):
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (dt + rc)


def thrust_curve_inverse(thrust, expo):
    if abs(expo) < 1e-6:
        return thrust
    return ((expo - 1.0) + math.sqrt((1.0 - expo) ** 2 + 4.0 * expo * thrust)) / (2.0 * expo)


def thrust_curve(r, expo):
    return (1.0 - expo) * r + expo * r * r


def thrust_to_actuator(thrust, fp):
    thrust = _clip(thrust, 0.0, 1.0)
    return fp.spin_min + (fp.spin_max - fp.spin_min) * thrust_curve_inverse(thrust, fp.thst_expo)


def rotor_thrust_n(actuator, a, fp):
    r = _clip((actuator - fp.spin_min) / (fp.spin_max - fp.spin_min), 0.0, 1.0)
    return a.rotor_thrust_max_n * thrust_curve(r, a.true_thrust_expo)


def hover_throttle(a, pl, fp):
    weight_frac = (a.mass_kg + pl.mass_kg) * GRAVITY_M_S2 / (4.0 * a.rotor_thrust_max_n)
    return thrust_curve(thrust_curve_inverse(weight_frac, a.true_thrust_expo), fp.thst_expo)


class Offsets:
    """flight.Offsets, mutable: AC_PosControl's NE offset targets and shaped offsets."""
    __slots__ = ("target_pos", "target_vel", "target_acc", "pos", "vel", "acc", "loops_since_set")

    def __init__(self):
        z2 = (0.0, 0.0)
        self.target_pos = self.target_vel = self.target_acc = z2
        self.pos = self.vel = self.acc = z2
        self.loops_since_set = 0


class FlightState:
    """flight.FlightState, mutable: the serial loop updates it in place."""
    __slots__ = ("att_target", "euler_rate_target", "rate_target_filt", "rate_err_prev",
                 "rate_d_filt", "rate_i", "yaw_err_filt", "shape_pos", "shape_vel", "shape_acc",
                 "vel_err_filt", "vel_derr_filt", "vel_i", "accz_err_filt", "accz_i", "offsets")

    def __init__(self, pos_ne):
        z3, z2 = (0.0, 0.0, 0.0), (0.0, 0.0)
        self.att_target = (1.0, 0.0, 0.0, 0.0)  # level, yaw 0
        self.euler_rate_target = self.rate_target_filt = self.rate_err_prev = z3
        self.rate_d_filt = self.rate_i = z3
        self.yaw_err_filt = 0.0
        self.shape_pos, self.shape_vel, self.shape_acc = tuple(pos_ne), z2, z2
        self.vel_err_filt = self.vel_derr_filt = self.vel_i = z2
        self.accz_err_filt = 0.0
        self.accz_i = 0.0
        self.offsets = Offsets()


class FlightGains:
    """Gains and filter coefficients that do not change during a rollout, computed once."""

    def __init__(self, fp: FlightStack, dt):
        self.p = fp
        self.dt = dt
        self.k_v = fp.shape_jerk_xy_m_s3 / fp.shape_accel_xy_m_s2
        self.offset_timeout_loops = round(flight.OFFSET_TARGET_TIMEOUT_S / dt)
        self.accel_max = GRAVITY_M_S2 * math.tan(fp.angle_max_rad)
        self.a_vel_e = lowpass_alpha(fp.vel_filt_e_hz, dt)
        self.a_vel_d = lowpass_alpha(fp.vel_filt_d_hz, dt)
        self.a_accz = lowpass_alpha(fp.accz_filt_hz, dt)
        self.a_rate = lowpass_alpha(fp.rate_filt_hz, dt)
        self.a_yaw = lowpass_alpha(fp.rate_yaw_filt_hz, dt)
        self.tc = max(fp.input_tc_s, flight.INPUT_TC_MIN_S)
        self.accel_lim = (fp.accel_rp_max_rad_s2, fp.accel_rp_max_rad_s2, fp.accel_y_max_rad_s2)
        self.lim_rp = _clip(fp.accel_rp_max_rad_s2 / 2.0, ACCEL_RP_CTRL_MIN, ACCEL_RP_CTRL_MAX)
        self.lim_y = _clip(fp.accel_y_max_rad_s2 / 2.0, ACCEL_Y_CTRL_MIN, ACCEL_Y_CTRL_MAX)
        self.kp = (fp.rate_rp_p, fp.rate_rp_p, fp.rate_yaw_p)
        self.ki = (fp.rate_rp_i, fp.rate_rp_i, fp.rate_yaw_i)
        self.kd = (fp.rate_rp_d, fp.rate_rp_d, 0.0)
        self.imax = fp.rate_rp_imax
        mode = fp.corr_mode
        self.fork = 1.0 if mode == flight.CORR_FORK else 0.0
        self.shaped = 1.0 if mode == flight.CORR_SHAPED else 0.0
        self.desired = 1.0 if mode == flight.CORR_DESIRED else 0.0


def _shape_xy(s: FlightState, target_ne, g: FlightGains):
    p, dt = g.p, g.dt
    k_p = 0.5 * g.k_v
    out = []
    for i in range(2):
        vel_des = sqrt_controller(target_ne[i] - s.shape_pos[i], k_p, p.shape_accel_xy_m_s2, dt)
        vel_des = _clip(vel_des, -p.shape_vel_xy_m_s, p.shape_vel_xy_m_s)
        acc_des = sqrt_controller(vel_des - s.shape_vel[i], g.k_v, p.shape_jerk_xy_m_s3, dt)
        acc_des = _clip(acc_des, -p.shape_accel_xy_m_s2, p.shape_accel_xy_m_s2)
        jerk_step = p.shape_jerk_xy_m_s3 * dt
        acc = s.shape_acc[i] + _clip(acc_des - s.shape_acc[i], -jerk_step, jerk_step)
        vel = s.shape_vel[i] + acc * dt
        out.append((s.shape_pos[i] + vel * dt, vel, acc))
    (px, vx, ax), (py, vy, ay) = out
    return (px, py), (vx, vy), (ax, ay)


# AP_Math/control.cpp (ArduPilot 4.6) on 2-vectors (tuples), as ap_math.py's *_ne functions.


def _limit_length(v, max_length):
    length = math.hypot(v[0], v[1])
    if length > max_length and length > 0.0:
        k = max_length / length
        return (v[0] * k, v[1] * k)
    return v


def _sqrt_controller_ne(error, p, lim, dt):
    length = math.hypot(error[0], error[1])
    if not length > 0.0:
        return (0.0, 0.0)
    k = sqrt_controller(length, p, lim, dt) / length
    return (error[0] * k, error[1] * k)


def _limit_correction_accel_ne(vel_input, accel, accel_max):
    v_len = math.hypot(vel_input[0], vel_input[1])
    if v_len == 0.0:
        return _limit_length(accel, accel_max)
    ux, uy = vel_input[0] / v_len, vel_input[1] / v_len
    along = ux * accel[0] + uy * accel[1]
    cross = (accel[0] - ux * along, accel[1] - uy * along)
    if along * along <= cross[0] * cross[0] + cross[1] * cross[1]:
        return _limit_length(accel, accel_max)
    cross = _limit_length(cross, ap_math.CORNER_ACCELERATION_RATIO * accel_max)
    along_max = math.sqrt(max(accel_max * accel_max - (cross[0] * cross[0] + cross[1] * cross[1]), 0.0))
    along = _clip(along, -along_max, along_max)
    return (cross[0] + ux * along, cross[1] + uy * along)


def _shape_pos_vel_accel_ne(pos_in, vel_in, acc_in, pos, vel, acc, fp, dt):
    """ap_math.shape_pos_vel_accel_ne: the new accel of the shaped path."""
    a_max, j_max = fp.shape_accel_xy_m_s2, fp.shape_jerk_xy_m_s3
    vel_t = _sqrt_controller_ne((pos_in[0] - pos[0], pos_in[1] - pos[1]), 0.5 * j_max / a_max, 0.5 * a_max, dt)
    vel_t = _limit_length(vel_t, fp.shape_vel_xy_m_s)
    vel_t = (vel_t[0] + vel_in[0], vel_t[1] + vel_in[1])
    acc_t = _sqrt_controller_ne((vel_t[0] - vel[0], vel_t[1] - vel[1]), j_max / a_max, j_max, dt)
    acc_t = _limit_correction_accel_ne(vel_t, acc_t, a_max)
    step = _limit_length((acc_t[0] + acc_in[0] - acc[0], acc_t[1] + acc_in[1] - acc[1]), j_max * dt)
    return (acc[0] + step[0], acc[1] + step[1])


def _update_offsets(o: Offsets, offset_set, pos_off, vel_off, acc_off, g: FlightGains):
    """flight.update_offsets (AC_PosControl::NE_update_offsets), in place."""
    dt = g.dt
    if offset_set:
        o.target_pos, o.target_vel, o.target_acc = tuple(pos_off), tuple(vel_off), tuple(acc_off)
        o.loops_since_set = 0
    else:
        o.loops_since_set = min(o.loops_since_set + 1, g.offset_timeout_loops + 1)
    if o.loops_since_set > g.offset_timeout_loops:
        o.target_pos = o.target_vel = o.target_acc = (0.0, 0.0)
    h = 0.5 * dt * dt
    tp, tv, ta = o.target_pos, o.target_vel, o.target_acc
    o.target_pos = (tp[0] + tv[0] * dt + ta[0] * h, tp[1] + tv[1] * dt + ta[1] * h)
    o.target_vel = (tv[0] + ta[0] * dt, tv[1] + ta[1] * dt)
    p, v, a = o.pos, o.vel, o.acc
    o.pos = (p[0] + v[0] * dt + a[0] * h, p[1] + v[1] * dt + a[1] * h)
    o.vel = (v[0] + a[0] * dt, v[1] + a[1] * dt)
    o.acc = _shape_pos_vel_accel_ne(o.target_pos, o.target_vel, o.target_acc, o.pos, o.vel, o.acc, g.p, dt)


def _position_xy(s: FlightState, pos_ned, vel_ned, target_ne, offset_cmd, g: FlightGains):
    p, dt = g.p, g.dt
    pos_t, vel_t, acc_t = _shape_xy(s, target_ne, g)
    o = s.offsets
    _update_offsets(o, *offset_cmd, g)
    err_f, derr_f, vel_i = [], [], []
    for i in range(2):
        vel_target = (vel_t[i] + sqrt_controller(pos_t[i] + o.pos[i] - pos_ned[i], p.pos_p, p.shape_accel_xy_m_s2, dt)
                      + o.vel[i])
        err = vel_target - vel_ned[i]
        ef = s.vel_err_filt[i] + g.a_vel_e * (err - s.vel_err_filt[i])
        derr = (ef - s.vel_err_filt[i]) / dt
        err_f.append(ef)
        derr_f.append(s.vel_derr_filt[i] + g.a_vel_d * (derr - s.vel_derr_filt[i]))
        vel_i.append(s.vel_i[i] + p.vel_i * ef * dt)
    scale = min(1.0, p.vel_imax_m_s2 / max(math.hypot(vel_i[0], vel_i[1]), 1e-9))
    vel_i = (vel_i[0] * scale, vel_i[1] * scale)
    accel = [acc_t[i] + o.acc[i] + p.vel_p * err_f[i] + vel_i[i] + p.vel_d * derr_f[i]
             for i in range(2)]
    scale = min(1.0, g.accel_max / max(math.hypot(accel[0], accel[1]), 1e-9))
    s.shape_pos, s.shape_vel, s.shape_acc = pos_t, vel_t, acc_t
    s.vel_err_filt, s.vel_derr_filt, s.vel_i = tuple(err_f), tuple(derr_f), vel_i
    return accel[0] * scale, accel[1] * scale


def accel_to_lean_angles(accel_ne, yaw):
    fwd = accel_ne[0] * math.cos(yaw) + accel_ne[1] * math.sin(yaw)
    right = -accel_ne[0] * math.sin(yaw) + accel_ne[1] * math.cos(yaw)
    pitch = math.atan(-fwd / GRAVITY_M_S2)
    roll = math.atan(right * math.cos(pitch) / GRAVITY_M_S2)
    return roll, pitch


def _altitude(s: FlightState, pos_ned, vel_ned, quat, accel_frd, alt_target, hover_thr, g: FlightGains):
    p, dt = g.p, g.dt
    alt, climb = -pos_ned[2], -vel_ned[2]
    vel_t = _clip(sqrt_controller(alt_target - alt, p.posz_p, flight.ACCEL_Z_MAX_M_S2, dt),
                  -flight.SPEED_Z_MAX_M_S, flight.SPEED_Z_MAX_M_S)
    acc_t = p.velz_p * (vel_t - climb)
    acc_up = -(quat_rotate(quat, accel_frd)[2] + GRAVITY_M_S2)
    err_cm = 100.0 * (acc_t - acc_up)
    s.accz_err_filt = s.accz_err_filt + g.a_accz * (err_cm - s.accz_err_filt)
    s.accz_i = _clip(s.accz_i + p.accz_i * s.accz_err_filt * dt, -p.accz_imax, p.accz_imax)
    return 0.001 * (p.accz_p * s.accz_err_filt + s.accz_i) + hover_thr


def _input_shaping_angle(error, rate_target, g: FlightGains):
    out = []
    for i in range(3):
        lim = g.accel_lim[i]
        desired = sqrt_controller(error[i], 1.0 / g.tc, lim, g.dt)
        stepped = rate_target[i] + (desired - rate_target[i]) / g.tc * g.dt
        out.append(_clip(stepped, rate_target[i] - lim * g.dt, rate_target[i] + lim * g.dt))
    return tuple(out)


def euler_rate_to_body_rate(euler, euler_rate):
    sr, cr = math.sin(euler[0]), math.cos(euler[0])
    sp, cp = math.sin(euler[1]), math.cos(euler[1])
    dr, dp, dy = euler_rate
    return (dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy)


def mix(throttle, rpy):
    m = [rpy[0] * ROLL_FACTOR[i] + rpy[1] * PITCH_FACTOR[i] + rpy[2] * YAW_FACTOR[i] for i in range(4)]
    lo, hi = min(m), max(m)
    span = max(hi - lo, 1.0)
    m = [v / span for v in m]
    thr = _clip(throttle, -lo / span, 1.0 - hi / span)
    return [_clip(thr + v, 0.0, 1.0) for v in m]


def flight_step(s: FlightState, pos_ned, vel_ned, quat, gyro_frd, accel_frd,
                target_ned, corr_euler, offset_cmd, hover_thr, g: FlightGains):
    """flight.step for yaw target 0: updates s, returns (actuator outputs [4], throttle).

    offset_cmd = (offset_set, pos_offset_ne, vel_offset_ne, accel_offset_ne), flight.Command's
    set_posvelaccel_offset fields."""
    p, dt = g.p, g.dt
    accel_ne = _position_xy(s, pos_ned, vel_ned, target_ned, offset_cmd, g)
    roll_t, pitch_t = accel_to_lean_angles(accel_ne, 0.0)
    throttle = _altitude(s, pos_ned, vel_ned, quat, accel_frd, -target_ned[2], hover_thr, g)

    q_fork = quat_from_euler(g.fork * corr_euler[0], g.fork * corr_euler[1], 0.0)
    att_target0 = quat_normalize(quat_mul(q_fork, s.att_target))
    target = (roll_t + g.desired * corr_euler[0], pitch_t + g.desired * corr_euler[1], 0.0)
    att_euler = quat_to_euler(att_target0)
    err = [target[i] - att_euler[i] for i in range(3)]
    err[2] = math.atan2(math.sin(err[2]), math.cos(err[2]))
    euler_rate_t = _input_shaping_angle(err, s.euler_rate_target, g)
    ang_vel_t = euler_rate_to_body_rate(att_euler, euler_rate_t)

    q_corr = quat_from_euler(g.shaped * corr_euler[0], g.shaped * corr_euler[1], 0.0)
    q_err = quat_mul(quat_conj(quat), quat_mul(q_corr, att_target0))
    e = quat_to_rotvec(q_err)
    ff = quat_rotate(quat_conj(q_err), ang_vel_t)
    rate_t = (sqrt_controller(e[0], p.ang_p, g.lim_rp, dt) + ff[0],
              sqrt_controller(e[1], p.ang_p, g.lim_rp, dt) + ff[1],
              sqrt_controller(e[2], p.ang_yaw_p, g.lim_y, dt) + ff[2])
    s.att_target = quat_normalize(quat_mul(att_target0, quat_from_rotvec(
        (ang_vel_t[0] * dt, ang_vel_t[1] * dt, ang_vel_t[2] * dt))))
    s.euler_rate_target = euler_rate_t

    rate_tf = tuple(s.rate_target_filt[i] + g.a_rate * (rate_t[i] - s.rate_target_filt[i]) for i in range(3))
    rerr = [rate_tf[i] - gyro_frd[i] for i in range(3)]
    s.yaw_err_filt = s.yaw_err_filt + g.a_yaw * (rerr[2] - s.yaw_err_filt)
    rerr[2] = s.yaw_err_filt
    d_f = tuple(s.rate_d_filt[i] + g.a_rate * ((rerr[i] - s.rate_err_prev[i]) / dt - s.rate_d_filt[i])
                for i in range(3))
    rate_i = tuple(_clip(s.rate_i[i] + g.ki[i] * rerr[i] * dt, -g.imax, g.imax) for i in range(3))
    rpy = [g.kp[i] * rerr[i] + rate_i[i] + g.kd[i] * d_f[i] for i in range(3)]
    s.rate_target_filt, s.rate_err_prev, s.rate_d_filt, s.rate_i = rate_tf, tuple(rerr), d_f, rate_i

    # AC_AttitudeMulti::get_throttle_boosted, then the mixer and the expo.
    cos_tilt = tilt_cos(quat)
    boosted = throttle * _clip(10.0 * cos_tilt, 0.0, 1.0) / _clip(cos_tilt, 0.5, 1.0)
    thr_out = _clip(boosted, 0.0, 1.0)
    actuator = [thrust_to_actuator(t, p) for t in mix(thr_out, rpy)]
    return actuator, thr_out


# ---------------------------------------------------------------------------------------------
# IMU (sensors.py, filters.py): LowPassFilter2p per channel, rotor tones and broadband vibration


def biquad_coefficients(cutoff_hz, sample_hz):
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    return (ohm * ohm / c, 2.0 * (ohm * ohm - 1.0) / c,
            (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


class Biquad:
    """ArduPilot's DigitalBiquadFilter (direct form II) on three channels, started in steady state."""
    __slots__ = ("b0", "a1", "a2", "d1", "d2")

    def __init__(self, x0, cutoff_hz, sample_hz):
        self.b0, self.a1, self.a2 = biquad_coefficients(cutoff_hz, sample_hz)
        self.d1 = [v / (4.0 * self.b0) for v in x0]
        self.d2 = list(self.d1)

    def apply(self, x):
        b0, a1, a2, d1, d2 = self.b0, self.a1, self.a2, self.d1, self.d2
        d0 = [x[i] - d1[i] * a1 - d2[i] * a2 for i in range(3)]
        y = [b0 * d0[i] + 2.0 * b0 * d1[i] + b0 * d2[i] for i in range(3)]
        self.d1, self.d2 = d0, d1
        return y


def vibration(t_s, phase, normal, sn: Sensors):
    """sensors.vibration for a given standard-normal draw (3,): two rotor tones plus white noise."""
    amp = math.sqrt(2.0) * sn.vibration_rms_m_s2  # tone RMS = vibration_rms
    w = 2.0 * math.pi * sn.rotor_freq_hz
    return [amp * (math.sin(w * t_s + phase[0][i]) + 0.5 * math.sin(2.0 * w * t_s + phase[1][i]))
            + sn.vibration_rms_m_s2 * normal[i] for i in range(3)]


# ---------------------------------------------------------------------------------------------
# observer (observer.py), both axes at once: x (2, 4) = [d, d_dot, c, omega], P (2, 4, 4)


def observer_init(o: Observer):
    w0 = _clip(o.w_init_rad_s, o.w_min_rad_s, o.w_max_rad_s)
    x = np.zeros((2, 4))
    x[:, 3] = w0
    return x, np.broadcast_to(o.p0 * np.eye(4), (2, 4, 4)).copy()


def amplitude(x):
    return np.sqrt(x[:, 0] ** 2 + (x[:, 1] / np.maximum(x[:, 3], OMEGA_FLOOR)) ** 2)


def observer_step(x, P_, z, o: Observer):
    """observer.step: hold flag, symplectic-Euler predict with the exact Jacobian, clipped-
    innovation update with the Joseph form. Returns the new (x, P)."""
    dt = o.dt_s
    online = 1.0 if o.freq_online >= 0.5 else 0.0
    hold = ((online == 0.0) | (amplitude(x) < o.amp_freeze_n)).astype(np.float64)
    d, w = x[:, 0], np.minimum(np.maximum(x[:, 3], o.w_min_rad_s), o.w_max_rad_s)
    F = np.zeros((2, 4, 4))
    F[:, 0, 0] = 1.0 - dt * dt * w * w
    F[:, 0, 1] = dt
    F[:, 0, 3] = -2.0 * dt * dt * w * d * online
    F[:, 1, 0] = -dt * w * w
    F[:, 1, 1] = 1.0
    F[:, 1, 3] = -2.0 * dt * w * d * online
    F[:, 2, 2] = F[:, 3, 3] = 1.0
    Pp = F @ P_ @ F.transpose(0, 2, 1)
    Pp[:, 0, 0] += o.q_d
    Pp[:, 1, 1] += o.q_dd
    Pp[:, 2, 2] += o.q_c
    Pp[:, 3, 3] += o.q_w * (1.0 - hold)
    Pp = 0.5 * (Pp + Pp.transpose(0, 2, 1))
    xp = np.empty((2, 4))
    xp[:, 1] = x[:, 1] - dt * w * w * d
    xp[:, 0] = d + dt * xp[:, 1]
    xp[:, 2] = x[:, 2]
    xp[:, 3] = w

    # np.minimum/np.maximum: np.clip costs microseconds of Python dispatch on 2 elements.
    r = np.minimum(np.maximum(z - (xp[:, 0] + xp[:, 2]), -o.inn_max_n), o.inn_max_n)
    PHt = Pp[:, :, 0] + Pp[:, :, 2]
    K = PHt / (PHt[:, 0] + PHt[:, 2] + o.r_meas)[:, None]
    K[:, 3] *= 1.0 - hold
    x_new = xp + K * r[:, None]
    x_new[:, 3] = np.minimum(np.maximum(x_new[:, 3], o.w_min_rad_s), o.w_max_rad_s)
    IKH = np.eye(4) - K[:, :, None] * H[None, None, :]
    P_new = IKH @ Pp @ IKH.transpose(0, 2, 1) + o.r_meas * K[:, :, None] * K[:, None, :]
    return x_new, 0.5 * (P_new + P_new.transpose(0, 2, 1))


# ---------------------------------------------------------------------------------------------
# damper (damper.py)


def damper_step(fade, x, enabled, dp: Damper, m_q, dt):
    """Advance the fade (timer, gain per axis, in place), return (dphi, dtheta)."""
    timer, gain = fade
    amp = amplitude(x).tolist()
    x = x.tolist()
    for i in range(2):
        timer[i] = timer[i] + dt if amp[i] < dp.fade_th_n else 0.0
        target = 0.0 if timer[i] > dp.fade_dly_s else 1.0
        tau = dp.fade_in_s if target > gain[i] else dp.fade_out_s
        gain[i] = gain[i] + dt / (dt + tau) * (target - gain[i])
    if dp.kc == 0.0 or not enabled:
        return 0.0, 0.0
    force_x = (x[0][0] + dp.pred_time_s * x[0][1] + x[0][2]) * gain[0]
    force_y = (x[1][0] + dp.pred_time_s * x[1][1] + x[1][2]) * gain[1]
    scale = dp.kc / m_q
    return (_clip(force_y * scale, -dp.theta_max_rad, dp.theta_max_rad),
            _clip(-force_x * scale, -dp.theta_max_rad, dp.theta_max_rad))


def accel_offset_ne(dphi, dtheta, yaw):
    a_fwd, a_right = -GRAVITY_M_S2 * math.tan(dtheta), GRAVITY_M_S2 * math.tan(dphi)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cy * a_fwd - sy * a_right, sy * a_fwd + cy * a_right)


# ---------------------------------------------------------------------------------------------
# the closed loop (rollout.py)


def _initial_data(model, a, fp, alt_m, hover_thr):
    d = mujoco.MjData(model)
    d.qpos[:] = [0.0, 0.0, alt_m, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    thrust = rotor_thrust_n(thrust_to_actuator(hover_thr, fp), a, fp)
    d.act[:] = thrust
    d.ctrl[:] = thrust
    mujoco.mj_forward(model, d)
    return d


def _point_velocity(cvel, xipos, root_com):
    """World velocity of a body's centre of mass from MuJoCo's com-based cvel (rollout.py)."""
    wx, wy, wz, vx, vy, vz = cvel
    rx, ry, rz = xipos[0] - root_com[0], xipos[1] - root_com[1], xipos[2] - root_com[2]
    return (vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx)


def _drag(c, v):
    k = -c * math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (k * v[0], k * v[1], k * v[2])


def run(params: SimParams, seed: int = 0, duration_s: float | None = None) -> dict[str, np.ndarray]:
    """One closed-loop rollout with classic MuJoCo; the 100 Hz traces of rollout.simulate's
    outputs="metrics" (vehicle_ned, payload_ned, ekf_freq_hz, corr_rad, tilt_rad,
    cable_angle_rad, kc, t_s; not the hover-thrust mass estimate), as float64 numpy arrays."""
    params = _concrete(params)
    a, pl, fp, sn, o, dp, sc = (params.airframe, params.payload, params.flight, params.sensors,
                                params.observer, params.damper, params.scenario)
    duration_s = sc.duration_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ParamError(f"duration_s = {duration_s!r} must be a positive number of seconds (baseline.run)")
    if float(dp.kc_mode) != 0.0 or float(sc.payload_change) != 0.0:
        raise ParamError("baseline.run: the gain schedule (damper.kc_mode 1) and a payload change "
                           "(scenario.payload_change) are not ported to the baseline; it flies a fixed k_c")
    ticks = rollout.n_ticks(duration_s)
    rng = np.random.default_rng(seed)

    model = plant.classic_model(a, pl)
    # MuJoCo would silently reset a diverging simulation to its initial state; MJX lets it run
    # into NaN. Keep the NaN too, so evaluate.figures flags both as diverged.
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    hover_thr = hover_throttle(a, pl, fp)
    d = _initial_data(model, a, fp, sc.hover_alt_m, hover_thr)
    gains = FlightGains(fp, DT)
    sd = d.sensordata.tolist()
    acc = [sd[0], -sd[1], -sd[2]]  # FLU -> FRD; the unfiltered first sample, as rollout.py
    accel_filt = Biquad(acc, sn.accel_filt_hz, PHYSICS_HZ)
    gyro_filt = Biquad((0.0, 0.0, 0.0), sn.gyro_filt_hz, PHYSICS_HZ)
    tone_phase = rng.uniform(0.0, 2.0 * math.pi, (2, 3)).tolist()
    normals = rng.standard_normal((ticks * SUBSTEPS, 3)).tolist()
    fs = FlightState((float(d.qpos[0]), -float(d.qpos[1])))
    x, P_ = observer_init(o)
    fade = ([0.0, 0.0], [1.0, 1.0])
    on_step = int(np.round(sc.control_on_s * PHYSICS_HZ))
    k0 = int(np.round(sc.kick_time_s * PHYSICS_HZ))
    k1 = k0 + int(np.round(sc.kick_duration_s * PHYSICS_HZ))
    kick = (sc.kick_force_n * math.cos(sc.kick_heading_rad), -sc.kick_force_n * math.sin(sc.kick_heading_rad), 0.0)
    target = (0.0, 0.0, -sc.hover_alt_m)
    inject_accel = dp.inject_accel

    out = {"vehicle_ned": np.empty((ticks, 3)), "payload_ned": np.empty((ticks, 3)),
           "ekf_freq_hz": np.empty((ticks, 2)), "corr_rad": np.empty((ticks, 2)),
           "tilt_rad": np.empty(ticks), "cable_angle_rad": np.empty(ticks),
           "kc": np.full(ticks, float(dp.kc))}     # the gain in use: fixed (kc_mode 0)
    V, C, L = plant.VEHICLE, plant.CABLE, plant.PAYLOAD
    xfrc = d.xfrc_applied
    step = 0
    for tick in range(ticks):
        # 100 Hz: observer on the horizontal disturbance force m_Q f_IMU (the thrust model
        # enters only F_dist,z, which the observer does not use; sensors.disturbance_force),
        # then the damper.
        x, P_ = observer_step(x, P_, np.array([o.mass_kg * acc[0], o.mass_kg * acc[1]]), o)
        dphi, dtheta = damper_step(fade, x, step >= on_step, dp, o.mass_kg, DT_CTRL)
        qpos = d.qpos.tolist()
        q = (qpos[3], qpos[4], -qpos[5], -qpos[6])  # NWU/FLU -> NED/FRD
        off = accel_offset_ne(dphi, dtheta, quat_to_euler(q)[2])
        corr = ((1.0 - inject_accel) * dphi, (1.0 - inject_accel) * dtheta)
        # set_posvelaccel_offset(0, 0, accel) once per 100 Hz tick, before the first of its
        # four 400 Hz loops (as rollout.py does).
        accel_off = (inject_accel * off[0], inject_accel * off[1])

        for substep in range(SUBSTEPS):
            offset_cmd = (substep == 0, (0.0, 0.0), (0.0, 0.0), accel_off)
            # IMU: MuJoCo's sensors of the last forward pass, plus vibration, filtered.
            sd = d.sensordata.tolist()
            vib = vibration(step * DT, tone_phase, normals[step], sn)
            acc = accel_filt.apply((sd[0] + vib[0], -sd[1] + vib[1], -sd[2] + vib[2]))
            gyr = gyro_filt.apply((sd[3], -sd[4], -sd[5]))

            qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
            actuator, _throttle = flight_step(
                fs, (qpos[0], -qpos[1], -qpos[2]), (qvel[0], -qvel[1], -qvel[2]),
                (qpos[3], qpos[4], -qpos[5], -qpos[6]), gyr, acc, target, corr, offset_cmd, hover_thr, gains)
            d.ctrl[:] = [rotor_thrust_n(u, a, fp) for u in actuator]

            # Drag on vehicle and payload from the last forward pass's velocities, and the kick.
            cvel, xipos = d.cvel, d.xipos
            root_com = d.subtree_com[V].tolist()
            f_veh = _drag(a.drag_coef_ns2_m2, _point_velocity(cvel[V].tolist(), xipos[V].tolist(), root_com))
            f_pay = _drag(pl.drag_coef_ns2_m2, _point_velocity(cvel[L].tolist(), xipos[L].tolist(), root_com))
            if k0 <= step < k1:
                f_pay = (f_pay[0] + kick[0], f_pay[1] + kick[1], f_pay[2] + kick[2])
            xfrc[V, :3] = f_veh
            xfrc[L, :3] = f_pay
            mujoco.mj_step(model, d)
            step += 1

        # Record: positions from the same kinematics pass (xpos), as rollout._record.
        xpos = d.xpos
        out["vehicle_ned"][tick] = (xpos[V, 0], -xpos[V, 1], -xpos[V, 2])
        out["payload_ned"][tick] = (xpos[L, 0], -xpos[L, 1], -xpos[L, 2])
        out["ekf_freq_hz"][tick] = x[:, 3] / (2.0 * math.pi)
        out["corr_rad"][tick] = (dphi, dtheta)
        qpos = d.qpos.tolist()
        out["tilt_rad"][tick] = math.acos(_clip(1 - 2 * (qpos[4] ** 2 + qpos[5] ** 2), -1.0, 1.0))
        v = xpos[L] - xpos[C]
        out["cable_angle_rad"][tick] = math.atan2(math.hypot(v[0], v[1]), -v[2])
        if not all(map(math.isfinite, qpos)):
            # Diverged: the rest of the trace is NaN, as the JAX rollout's would be.
            for trace in out.values():
                trace[tick:] = np.nan
            break
    out["t_s"] = (np.arange(ticks) + 1) * DT_CTRL
    return out


def steps_per_second(params: SimParams, n_rollouts: int, duration_s: float) -> dict:
    """Run n_rollouts one after another (seeds 0..n-1) and time them.

    A step is one 400 Hz physics step with its controller, sensing and (every fourth) the
    100 Hz observer and damper; the wall time includes each rollout's model build and setup,
    as a user's loop over conditions would.
    """
    if not isinstance(n_rollouts, (int, np.integer)) or isinstance(n_rollouts, bool) or n_rollouts < 1:
        raise ParamError(f"n_rollouts = {n_rollouts!r} must be a positive integer (baseline.steps_per_second)")
    n_steps = int(n_rollouts) * rollout.n_ticks(duration_s) * SUBSTEPS
    start = time.perf_counter()
    for seed in range(int(n_rollouts)):
        run(params, seed=seed, duration_s=duration_s)
    wall = time.perf_counter() - start
    return {"steps_per_s": n_steps / wall, "wall_s": wall, "n_steps": n_steps}
