"""ArduPilot's AP_Math shaping laws (AP_Math/control.cpp as of 4.6, Vector2f::limit_length) in JAX.

`sqrt_controller` is the scalar law of every P stage of the cascade (flight.py); the *_ne
functions are the two-dimensional ones AC_PosControl shapes its North-East offsets with
(vectors of shape (2,)): shape_pos_vel_accel_ne returns the new accel of the shaped path,
update_pos_vel_accel_ne advances pos and vel by it.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

# CORNER_ACCELERATION_RATIO 1/sqrt(2) [AP AP_Math/control.cpp]: share of the accel limit kept
# for the cross-track correction when shape_vel_accel_xy limits its correction.
CORNER_ACCELERATION_RATIO = 1.0 / math.sqrt(2.0)


def sqrt_controller(error, p, second_ord_lim, dt):
    """AP_Math sqrt_controller: linear near zero, square root beyond, never overshoots in one dt."""
    p = jnp.asarray(p)
    lim = jnp.asarray(second_ord_lim)
    safe_p = jnp.where(p > 0, p, 1.0)
    linear_dist = lim / (safe_p * safe_p)
    sq = jnp.sqrt(jnp.maximum(2.0 * lim * (jnp.abs(error) - 0.5 * linear_dist), 0.0))
    shaped = jnp.where(jnp.abs(error) > linear_dist, jnp.sign(error) * sq, error * p)
    # p == 0: pure sqrt law; lim <= 0: pure linear law.
    pure_sqrt = jnp.sign(error) * jnp.sqrt(2.0 * jnp.maximum(lim, 0.0) * jnp.abs(error))
    out = jnp.where(lim <= 0, error * p, jnp.where(p > 0, shaped, pure_sqrt))
    return jnp.clip(out, -jnp.abs(error) / dt, jnp.abs(error) / dt)


def limit_length(v, max_length):
    """Vector2f::limit_length: scale v down to max_length if it is longer."""
    length = jnp.linalg.norm(v)
    over = (length > max_length) & (length > 0.0)
    return v * jnp.where(over, max_length / jnp.where(over, length, 1.0), 1.0)


def sqrt_controller_ne(error, p, second_ord_lim, dt):
    """sqrt_controller(Vector2f): the scalar law on the error's length, along its direction."""
    length = jnp.linalg.norm(error)
    safe = jnp.where(length > 0.0, length, 1.0)
    return jnp.where(length > 0.0, error * (sqrt_controller(length, p, second_ord_lim, dt) / safe), 0.0)


def limit_correction_accel_ne(vel_input, accel, accel_max):
    """shape_vel_accel_xy's limit of the correction accel to accel_max: a plain length limit
    unless the along-track part (along vel_input) dominates; then the cross-track part keeps
    up to accel_max / sqrt(2) and the along-track part gets what is left."""
    v_len = jnp.linalg.norm(vel_input)
    unit = vel_input / jnp.where(v_len > 0.0, v_len, 1.0)
    along = jnp.dot(unit, accel)
    cross = accel - unit * along
    cross_lim = limit_length(cross, CORNER_ACCELERATION_RATIO * accel_max)
    along_max = jnp.sqrt(jnp.maximum(accel_max * accel_max - jnp.dot(cross_lim, cross_lim), 0.0))
    cornered = cross_lim + unit * jnp.clip(along, -along_max, along_max)
    plain = (v_len == 0.0) | (along * along <= jnp.dot(cross, cross))
    return jnp.where(plain, limit_length(accel, accel_max), cornered)


def shape_accel_ne(accel_input, accel, jerk_max, dt):
    """shape_accel_xy: move accel towards accel_input by at most jerk_max * dt."""
    return accel + limit_length(accel_input - accel, jerk_max * dt)


def shape_vel_accel_ne(vel_input, accel_input, vel, accel, accel_max, jerk_max, dt):
    """shape_vel_accel_xy (limit_total false): sqrt law on the velocity error with gain
    jerk/accel and second-order limit jerk, correction limited, plus the input accel."""
    k_a = jerk_max / accel_max
    accel_target = sqrt_controller_ne(vel_input - vel, k_a, jerk_max, dt)
    accel_target = limit_correction_accel_ne(vel_input, accel_target, accel_max) + accel_input
    return shape_accel_ne(accel_target, accel, jerk_max, dt)


def shape_pos_vel_accel_ne(pos_input, vel_input, accel_input, pos, vel, accel,
                           vel_max, accel_max, jerk_max, dt):
    """shape_pos_vel_accel_xy (limit_total false): returns the new accel of the shaped path.

    The position law has gain jerk / (2 accel) and limit accel / 2 (half the braking accel,
    to leave room for cornering), its velocity is limited to vel_max, then shape_vel_accel."""
    k_v = 0.5 * jerk_max / accel_max
    vel_target = limit_length(sqrt_controller_ne(pos_input - pos, k_v, 0.5 * accel_max, dt), vel_max)
    return shape_vel_accel_ne(vel_target + vel_input, accel_input, vel, accel, accel_max, jerk_max, dt)


def update_pos_vel_accel_ne(pos, vel, accel, dt):
    """update_pos_vel_accel_xy without a limit vector: constant-accel step of pos and vel."""
    return pos + vel * dt + accel * 0.5 * dt * dt, vel + accel * dt
