"""ArduPilot-Copter-like flight stack at 400 Hz, in ArduPilot's frames (NED earth, FRD body).

The cascade of AC_PosControl.cpp, AC_AttitudeControl.cpp and AP_MotorsMulticopter.cpp: shaped
position target -> velocity PID -> lean angles -> attitude input shaping -> angle P -> rate PID
-> mixer -> MOT_THST_EXPO linearisation; the altitude loop beside it. `init(pos)`, then
`step(state, Measurement, Command, FlightStack, hover_throttle, dt)` per loop returns the
actuator outputs. The damper's correction enters through `Command` (a quaternion into the
attitude target, `Command.corr_mode`, or AC_PosControl's NE offsets). The shaping laws are in
ap_math.py. What is reproduced and simplified, and how the offsets respond: docs/models.md,
"sim/flight.py".
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from swingjax.sim import frames, plant
from swingjax.sim.ap_math import shape_pos_vel_accel_ne, sqrt_controller, update_pos_vel_accel_ne
from swingjax.sim.filters import lowpass_alpha
from swingjax.sim.params import Airframe, FlightStack, GRAVITY_M_S2, Payload, pytree_dataclass

ACCEL_Z_MAX_M_S2 = 2.5  # PILOT_ACCEL_Z 250 cm/s^2: vertical accel limit of the z shaping [AP]
SPEED_Z_MAX_M_S = 2.5  # PILOT_SPEED_UP 250 cm/s [AP]
# AC_ATTITUDE_ACCEL_RP_CONTROLLER_MIN/MAX_RADSS: bounds of the angle-P sqrt limit [AP]
ACCEL_RP_CTRL_MIN = jnp.deg2rad(40.0)
ACCEL_RP_CTRL_MAX = jnp.deg2rad(720.0)
ACCEL_Y_CTRL_MIN = jnp.deg2rad(10.0)
ACCEL_Y_CTRL_MAX = jnp.deg2rad(120.0)

# Quad-X mixer factors after ArduPilot's normalisation (max 0.5), motor order of plant.py.
# roll factor cos(angle + 90 deg), pitch factor cos(angle), both normalised to +-0.5.
ROLL_FACTOR = jnp.array([-0.5, 0.5, 0.5, -0.5])
PITCH_FACTOR = jnp.array([0.5, -0.5, 0.5, -0.5])
YAW_FACTOR = 0.5 * jnp.array([1.0, 1.0, -1.0, -1.0])  # CCW motors yaw right when sped up

# POSCONTROL_POSVELACCEL_OFFSET_TARGET_TIMEOUT_MS 3000 [AP AC_PosControl.cpp]: offset targets
# not refreshed for this long are zeroed.
OFFSET_TARGET_TIMEOUT_S = 3.0

INPUT_TC_MIN_S = 0.01  # s, the floor this model puts under ATC_INPUT_TC (0 would divide by zero)


def input_shaping_angle(error, input_tc, accel_max, rate_target, dt, rate_stage=1.0):
    """AC_AttitudeControl::input_shaping_angle then input_shaping_ang_vel (no rate limit).

    The desired rate is a sqrt law on the angle error with gain 1/ATC_INPUT_TC. With rate_stage
    1 the target rate approaches it with time constant ATC_INPUT_TC (a second order in all);
    with 0 it is the desired rate itself, as in ArduPilot (input_shaping_ang_vel is called with
    input_tc 0 there). Either way its change is limited to accel_max * dt.
    """
    tc = jnp.maximum(input_tc, INPUT_TC_MIN_S)
    desired = sqrt_controller(error, 1.0 / tc, accel_max, dt)
    stepped = jnp.where(rate_stage > 0.5, rate_target + (desired - rate_target) / tc * dt, desired)
    return jnp.clip(stepped, rate_target - accel_max * dt, rate_target + accel_max * dt)


def euler_rate_to_body_rate(euler, euler_rate):
    roll, pitch = euler[0], euler[1]
    sr, cr = jnp.sin(roll), jnp.cos(roll)
    sp, cp = jnp.sin(pitch), jnp.cos(pitch)
    dr, dp, dy = euler_rate[0], euler_rate[1], euler_rate[2]
    return jnp.stack([dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy])


def accel_to_lean_angles(accel_ne, yaw):
    """AC_PosControl::accel_to_lean_angles (NE accel in m/s^2 -> roll, pitch in rad)."""
    fwd = accel_ne[0] * jnp.cos(yaw) + accel_ne[1] * jnp.sin(yaw)
    right = -accel_ne[0] * jnp.sin(yaw) + accel_ne[1] * jnp.cos(yaw)
    pitch = jnp.arctan(-fwd / GRAVITY_M_S2)
    roll = jnp.arctan(right * jnp.cos(pitch) / GRAVITY_M_S2)
    return roll, pitch


def thrust_curve_inverse(thrust, expo):
    """AP_MotorsMulticopter::apply_thrust_curve_and_volt_scaling (no battery sag): thrust -> r."""
    safe = jnp.where(jnp.abs(expo) < 1e-6, 1.0, expo)
    r = ((safe - 1.0) + jnp.sqrt((1.0 - safe) ** 2 + 4.0 * safe * thrust)) / (2.0 * safe)
    return jnp.where(jnp.abs(expo) < 1e-6, thrust, r)


def thrust_to_actuator(thrust, p: FlightStack):
    thrust = jnp.clip(thrust, 0.0, 1.0)
    return p.spin_min + (p.spin_max - p.spin_min) * thrust_curve_inverse(thrust, p.thst_expo)


def hover_throttle(airframe: Airframe, payload: Payload, p: FlightStack):
    """Throttle at which the vehicle hovers: the value MOT_HOVER_LEARN converges to.

    The true rotors produce T_max * plant.thrust_curve(r, true_expo); ArduPilot believes
    thrust = u with r = thrust_curve_inverse(u, MOT_THST_EXPO), the inverse of the same family.
    """
    weight_frac = (airframe.mass_kg + payload.mass_kg) * GRAVITY_M_S2 / (4.0 * airframe.rotor_thrust_max_n)
    r = thrust_curve_inverse(weight_frac, airframe.true_thrust_expo)
    return plant.thrust_curve(r, p.thst_expo)


# Where the damper's correction quaternion enters the attitude controller (Command.corr_mode).
# FORK: as the authors' fork does (AC_AttitudeControl::update_attitude_target, called by every
#   input_* function, i.e. once per 400 Hz loop): _attitude_target = q_corr * _attitude_target,
#   a left (earth-frame) multiply before the input shaping reads the target. Applied every loop,
#   so a constant correction is a rotation *increment* per loop that the shaper pulls back.
# SHAPED: multiplied into the shaped target used by the angle P only (a fixed offset after shaping).
# DESIRED: added to the euler angles the position controller demands, before input shaping
#   (a fixed offset that passes the ATC_INPUT_TC shaping).
CORR_FORK, CORR_SHAPED, CORR_DESIRED = 0.0, 1.0, 2.0


@pytree_dataclass
class Measurement:
    """What the flight controller knows at one 400 Hz step (NED/FRD)."""
    pos_ned: jnp.ndarray  # (3,) m
    vel_ned: jnp.ndarray  # (3,) m/s
    quat: jnp.ndarray  # (4,) attitude FRD->NED
    gyro_frd: jnp.ndarray  # (3,) rad/s, filtered
    accel_frd: jnp.ndarray  # (3,) m/s^2 specific force, filtered


@pytree_dataclass
class Command:
    pos_target_ned: jnp.ndarray  # (3,) waypoint; the shaping makes the trajectory
    yaw_target_rad: jnp.ndarray  # ()
    corr_euler: jnp.ndarray  # (2,) [dphi, dtheta] rad, the damper's correction
    corr_mode: jnp.ndarray  # () where the correction enters; see CORR_* below
    accel_offset_ne: jnp.ndarray  # (2,) m/s^2, set_posvelaccel_offset's acceleration
    # set_posvelaccel_offset's position [m] and velocity [m/s]; the applet sends zeros.
    pos_offset_ne: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    vel_offset_ne: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    # 1: the script called set_posvelaccel_offset before this loop (the offset targets are
    # overwritten by the three offsets above); 0: no call, the targets keep integrating and
    # time out after OFFSET_TARGET_TIMEOUT_S. The default 1 is a call before every loop.
    offset_set: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.ones(()))


@pytree_dataclass
class Offsets:
    """AC_PosControl's NE offsets (NED frame, North-East part)."""
    target_pos: jnp.ndarray  # (2,) m, _pos_offset_target: set by the script, integrated forward
    target_vel: jnp.ndarray  # (2,) m/s
    target_acc: jnp.ndarray  # (2,) m/s^2
    pos: jnp.ndarray  # (2,) m, _pos_offset: shaped towards the target, used by the controller
    vel: jnp.ndarray  # (2,) m/s
    acc: jnp.ndarray  # (2,) m/s^2
    loops_since_set: jnp.ndarray  # () 400 Hz loops since the script's last call (timeout)


def offsets_init() -> Offsets:
    z2 = jnp.zeros(2)
    return Offsets(target_pos=z2, target_vel=z2, target_acc=z2, pos=z2, vel=z2, acc=z2,
                   loops_since_set=jnp.zeros(()))


@pytree_dataclass
class FlightState:
    att_target: jnp.ndarray  # (4,) shaped attitude target
    euler_rate_target: jnp.ndarray  # (3,)
    rate_target_filt: jnp.ndarray  # (3,)
    rate_err_prev: jnp.ndarray  # (3,)
    rate_d_filt: jnp.ndarray  # (3,)
    rate_i: jnp.ndarray  # (3,)
    yaw_err_filt: jnp.ndarray  # ()
    shape_pos: jnp.ndarray  # (2,) shaped horizontal target
    shape_vel: jnp.ndarray  # (2,)
    shape_acc: jnp.ndarray  # (2,)
    vel_err_filt: jnp.ndarray  # (2,)
    vel_derr_filt: jnp.ndarray  # (2,)
    vel_i: jnp.ndarray  # (2,)
    accz_err_filt: jnp.ndarray  # ()
    accz_i: jnp.ndarray  # () throttle units
    roll_pitch_target: jnp.ndarray  # (2,) lean angles from the position controller (trace)
    offsets: Offsets  # the NE position/velocity/acceleration offsets


def init(pos_ned, yaw=0.0) -> FlightState:
    z3, z2 = jnp.zeros(3), jnp.zeros(2)
    return FlightState(
        att_target=frames.quat_from_euler(0.0, 0.0, yaw) * jnp.ones(4),
        euler_rate_target=z3, rate_target_filt=z3, rate_err_prev=z3, rate_d_filt=z3, rate_i=z3,
        yaw_err_filt=jnp.zeros(()), shape_pos=pos_ned[:2], shape_vel=z2, shape_acc=z2,
        vel_err_filt=z2, vel_derr_filt=z2, vel_i=z2, accz_err_filt=jnp.zeros(()),
        accz_i=jnp.zeros(()), roll_pitch_target=z2, offsets=offsets_init())


def _shape_xy(s: FlightState, target_ne, p: FlightStack, dt):
    """Kinematic target shaping (shape_pos_vel_accel): sqrt laws, accel and jerk limits."""
    k_v = p.shape_jerk_xy_m_s3 / p.shape_accel_xy_m_s2
    k_p = 0.5 * k_v
    vel_des = sqrt_controller(target_ne - s.shape_pos, k_p, p.shape_accel_xy_m_s2, dt)
    vel_des = jnp.clip(vel_des, -p.shape_vel_xy_m_s, p.shape_vel_xy_m_s)
    acc_des = sqrt_controller(vel_des - s.shape_vel, k_v, p.shape_jerk_xy_m_s3, dt)
    acc_des = jnp.clip(acc_des, -p.shape_accel_xy_m_s2, p.shape_accel_xy_m_s2)
    acc = s.shape_acc + jnp.clip(acc_des - s.shape_acc, -p.shape_jerk_xy_m_s3 * dt, p.shape_jerk_xy_m_s3 * dt)
    vel = s.shape_vel + acc * dt
    pos = s.shape_pos + vel * dt
    return pos, vel, acc


def update_offsets(o: Offsets, c: Command, p: FlightStack, dt) -> Offsets:
    """AC_PosControl::NE_update_offsets after the script's set_posvelaccel_offset (if any)."""
    set_now = c.offset_set > 0.5
    loops = jnp.where(set_now, 0.0, o.loops_since_set + 1.0)
    timeout_loops = jnp.round(OFFSET_TARGET_TIMEOUT_S / dt)
    live = loops <= timeout_loops  # ArduPilot: now - last_set > 3000 ms zeroes the targets
    target_pos = jnp.where(live, jnp.where(set_now, c.pos_offset_ne, o.target_pos), 0.0)
    target_vel = jnp.where(live, jnp.where(set_now, c.vel_offset_ne, o.target_vel), 0.0)
    target_acc = jnp.where(live, jnp.where(set_now, c.accel_offset_ne, o.target_acc), 0.0)
    target_pos, target_vel = update_pos_vel_accel_ne(target_pos, target_vel, target_acc, dt)
    pos, vel = update_pos_vel_accel_ne(o.pos, o.vel, o.acc, dt)
    acc = shape_pos_vel_accel_ne(target_pos, target_vel, target_acc, pos, vel, o.acc,
                                 p.shape_vel_xy_m_s, p.shape_accel_xy_m_s2, p.shape_jerk_xy_m_s3, dt)
    return Offsets(target_pos=target_pos, target_vel=target_vel, target_acc=target_acc,
                   pos=pos, vel=vel, acc=acc,
                   loops_since_set=jnp.minimum(loops, timeout_loops + 1.0))  # bounded counter


def _position_xy(s: FlightState, m: Measurement, c: Command, p: FlightStack, dt):
    pos_t, vel_t, acc_t = _shape_xy(s, c.pos_target_ned[:2], p, dt)
    off = update_offsets(s.offsets, c, p, dt)
    accel_max = GRAVITY_M_S2 * jnp.tan(p.angle_max_rad)
    vel_target = (vel_t + sqrt_controller(pos_t + off.pos - m.pos_ned[:2], p.pos_p, p.pos_corr_accel_m_s2, dt)
                  + off.vel)
    err = vel_target - m.vel_ned[:2]
    err_f = s.vel_err_filt + lowpass_alpha(p.vel_filt_e_hz, dt) * (err - s.vel_err_filt)
    derr = (err_f - s.vel_err_filt) / dt
    derr_f = s.vel_derr_filt + lowpass_alpha(p.vel_filt_d_hz, dt) * (derr - s.vel_derr_filt)
    vel_i = s.vel_i + p.vel_i * err_f * dt
    vel_i = vel_i * jnp.minimum(1.0, p.vel_imax_m_s2 / jnp.maximum(jnp.linalg.norm(vel_i), 1e-9))
    accel = acc_t + off.acc + p.vel_p * err_f + vel_i + p.vel_d * derr_f
    norm = jnp.linalg.norm(accel)
    accel = accel * jnp.minimum(1.0, accel_max / jnp.maximum(norm, 1e-9))
    return accel, (pos_t, vel_t, acc_t, err_f, derr_f, vel_i, off)


def _altitude(s: FlightState, m: Measurement, c: Command, p: FlightStack, hover_thr, dt):
    """AC_PosControl::update_z_controller in ArduPilot's units (cm, throttle/1000 for the PID)."""
    alt, climb = -m.pos_ned[2], -m.vel_ned[2]
    alt_t = -c.pos_target_ned[2]
    vel_t = jnp.clip(sqrt_controller(alt_t - alt, p.posz_p, ACCEL_Z_MAX_M_S2, dt), -SPEED_Z_MAX_M_S, SPEED_Z_MAX_M_S)
    acc_t = p.velz_p * (vel_t - climb)
    acc_earth = frames.quat_rotate(m.quat, m.accel_frd)  # specific force in NED
    acc_up = -(acc_earth[2] + GRAVITY_M_S2)
    err_cm = 100.0 * (acc_t - acc_up)
    err_f = s.accz_err_filt + lowpass_alpha(p.accz_filt_hz, dt) * (err_cm - s.accz_err_filt)
    acc_i = jnp.clip(s.accz_i + p.accz_i * err_f * dt, -p.accz_imax, p.accz_imax)
    throttle = 0.001 * (p.accz_p * err_f + acc_i) + hover_thr
    return throttle, err_f, acc_i


def _angle_boost(throttle, quat):
    """AC_AttitudeMulti::get_throttle_boosted."""
    cos_tilt = frames.tilt_cos(quat)
    inverted_factor = jnp.clip(10.0 * cos_tilt, 0.0, 1.0)
    boost = 1.0 / jnp.clip(cos_tilt, 0.5, 1.0)
    return throttle * inverted_factor * boost


def mix(throttle, rpy):
    """Quad-X mixer: roll/pitch/yaw kept (scaled if they span more than the range), throttle shifted."""
    rpy_m = rpy[0] * ROLL_FACTOR + rpy[1] * PITCH_FACTOR + rpy[2] * YAW_FACTOR
    span = jnp.max(rpy_m) - jnp.min(rpy_m)
    rpy_m = rpy_m / jnp.maximum(span, 1.0)
    thr = jnp.clip(throttle, -jnp.min(rpy_m), 1.0 - jnp.max(rpy_m))
    return jnp.clip(thr + rpy_m, 0.0, 1.0)


def step(s: FlightState, m: Measurement, c: Command, p: FlightStack, hover_thr, dt):
    """One 400 Hz loop. Returns (state, actuator outputs (4,), collective throttle)."""
    # Position and altitude controllers.
    accel_ne, (pos_t, vel_t, acc_t, verr_f, vderr_f, vel_i, offsets) = _position_xy(s, m, c, p, dt)
    roll_t, pitch_t = accel_to_lean_angles(accel_ne, c.yaw_target_rad)
    throttle, accz_err_f, accz_i = _altitude(s, m, c, p, hover_thr, dt)

    # Attitude input shaping on the euler target (rate feed-forward enabled).
    fork = (c.corr_mode == CORR_FORK).astype(jnp.float32)
    desired = (c.corr_mode == CORR_DESIRED).astype(jnp.float32)
    shaped = (c.corr_mode == CORR_SHAPED).astype(jnp.float32)
    q_fork = frames.quat_from_euler(fork * c.corr_euler[0], fork * c.corr_euler[1], 0.0)
    att_target0 = frames.quat_normalize(frames.quat_mul(q_fork, s.att_target))
    target = jnp.stack([roll_t + desired * c.corr_euler[0], pitch_t + desired * c.corr_euler[1],
                        c.yaw_target_rad])
    att_euler = frames.quat_to_euler(att_target0)
    err = target - att_euler
    err = err.at[2].set(jnp.arctan2(jnp.sin(err[2]), jnp.cos(err[2])))
    accel_lim = jnp.stack([p.accel_rp_max_rad_s2, p.accel_rp_max_rad_s2, p.accel_y_max_rad_s2])
    euler_rate_t = input_shaping_angle(err, p.input_tc_s, accel_lim, s.euler_rate_target, dt, p.shaping_rate_stage)
    ang_vel_t = euler_rate_to_body_rate(att_euler, euler_rate_t)

    # attitude_controller_run_quat: angle P on the error to the (corrected) target + feed-forward.
    q_corr = frames.quat_from_euler(shaped * c.corr_euler[0], shaped * c.corr_euler[1], 0.0)
    q_target = frames.quat_mul(q_corr, att_target0)
    q_err = frames.quat_mul(frames.quat_conj(m.quat), q_target)
    e = frames.quat_to_rotvec(q_err)
    lim_rp = jnp.clip(p.accel_rp_max_rad_s2 / 2.0, ACCEL_RP_CTRL_MIN, ACCEL_RP_CTRL_MAX)
    lim_y = jnp.clip(p.accel_y_max_rad_s2 / 2.0, ACCEL_Y_CTRL_MIN, ACCEL_Y_CTRL_MAX)
    rate_t = jnp.stack([
        sqrt_controller(e[0], p.ang_p, lim_rp, dt),
        sqrt_controller(e[1], p.ang_p, lim_rp, dt),
        sqrt_controller(e[2], p.ang_yaw_p, lim_y, dt)])
    rate_t = rate_t + frames.quat_rotate(frames.quat_conj(q_err), ang_vel_t)
    att_target = frames.quat_normalize(frames.quat_mul(att_target0, frames.quat_from_rotvec(ang_vel_t * dt)))

    # Rate PIDs (AC_PID): target filter, error, derivative filter, integrator with IMAX.
    a_t = lowpass_alpha(p.rate_filt_hz, dt)
    rate_tf = s.rate_target_filt + a_t * (rate_t - s.rate_target_filt)
    rerr = rate_tf - m.gyro_frd
    yaw_err_f = s.yaw_err_filt + lowpass_alpha(p.rate_yaw_filt_hz, dt) * (rerr[2] - s.yaw_err_filt)
    rerr = rerr.at[2].set(yaw_err_f)
    d_raw = (rerr - s.rate_err_prev) / dt
    d_f = s.rate_d_filt + a_t * (d_raw - s.rate_d_filt)
    kp = jnp.stack([p.rate_rp_p, p.rate_rp_p, p.rate_yaw_p])
    ki = jnp.stack([p.rate_rp_i, p.rate_rp_i, p.rate_yaw_i])
    kd = jnp.stack([p.rate_rp_d, p.rate_rp_d, 0.0])
    imax = jnp.stack([p.rate_rp_imax, p.rate_rp_imax, p.rate_rp_imax])
    rate_i = jnp.clip(s.rate_i + ki * rerr * dt, -imax, imax)
    rpy = kp * rerr + rate_i + kd * d_f

    thr_out = jnp.clip(_angle_boost(throttle, m.quat), 0.0, 1.0)
    motor_thrust = mix(thr_out, rpy)
    actuator = thrust_to_actuator(motor_thrust, p)

    new = FlightState(
        att_target=att_target, euler_rate_target=euler_rate_t, rate_target_filt=rate_tf,
        rate_err_prev=rerr, rate_d_filt=d_f, rate_i=rate_i, yaw_err_filt=yaw_err_f,
        shape_pos=pos_t, shape_vel=vel_t, shape_acc=acc_t, vel_err_filt=verr_f,
        vel_derr_filt=vderr_f, vel_i=vel_i, accz_err_filt=accz_err_f, accz_i=accz_i,
        roll_pitch_target=jnp.stack([roll_t, pitch_t]), offsets=offsets)
    return new, actuator, thr_out
