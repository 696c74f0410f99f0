"""Correction angles from the estimated swing force, the authors' output fade, and the two ways
the correction can enter the flight stack (a quaternion into the attitude target, or a
feed-forward acceleration through the position controller: `accel_offset_ne`).

Frames: ArduPilot body FRD, pitch positive nose-up; a payload swung forward gives a nose-down
correction that follows the swing (paper, eq. corr_roll / corr_pitch). The fade follows the
fork's AP_Observer.cpp (`ekf_update_axis`); its equations and what is inferred:
docs/models.md, "sim/damper.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim import params
from swingjax.sim.params import pytree_dataclass


def _f32(v):
    return jnp.asarray(v, jnp.float32)


def correction_angles(force_xy, kc, theta_max, m_q):
    """(dphi, dtheta) [rad] from the body-frame force estimate (..., 2) [N], unfaded."""
    force_xy = _f32(force_xy)
    scale = _f32(kc) / _f32(m_q)
    theta_max = _f32(theta_max)
    dphi = jnp.clip(force_xy[..., 1] * scale, -theta_max, theta_max)
    dtheta = jnp.clip(-force_xy[..., 0] * scale, -theta_max, theta_max)
    return dphi, dtheta


@pytree_dataclass
class DamperState:
    fade_timer_s: jax.Array  # (2,) time the amplitude of axis X, Y has been below FADE_TH
    fade_gain: jax.Array     # (2,) output gain of axis X (pitch), Y (roll), in [0, 1]
    kc: jax.Array            # () scheduled k_c [rad/(m/s^2)]; NaN until the first step


def init() -> DamperState:
    return DamperState(fade_timer_s=jnp.zeros(2, jnp.float32),
                       fade_gain=jnp.ones(2, jnp.float32),
                       kc=jnp.full((), jnp.nan, jnp.float32))


def fade_update(state: DamperState, amplitude_xy, p: params.Damper, dt) -> DamperState:
    dt = _f32(dt)
    low = _f32(amplitude_xy) < _f32(p.fade_th_n)
    timer = jnp.where(low, state.fade_timer_s + dt, 0.0)
    target = jnp.where(timer > _f32(p.fade_dly_s), 0.0, 1.0)
    tau = jnp.where(target > state.fade_gain, _f32(p.fade_in_s), _f32(p.fade_out_s))
    gain = state.fade_gain + dt / (dt + tau) * (target - state.fade_gain)
    return DamperState(fade_timer_s=timer, fade_gain=gain, kc=state.kc)


def scheduled_kc_target(m_est_kg, payload_present, p: params.Damper, m_q, g):
    """k_c that holds the lean feedback at G* = g_target: G* m_Q / (m_L g), clipped to [kc_min, kc_max].

    Without a detected payload it falls back to the configured kc (clipped the same way).
    """
    m_l = jnp.maximum(_f32(m_est_kg), 1e-3)  # a guard only: below mest_lift_kg the fallback applies
    target = _f32(p.g_target) * _f32(m_q) / (m_l * _f32(g))
    target = jnp.where(payload_present & jnp.isfinite(target), target, _f32(p.kc))
    return jnp.clip(target, _f32(p.kc_min), _f32(p.kc_max))


def schedule_step(state: DamperState, m_est_kg, payload_present, m_heavy_kg, heavy_present, settled,
                  p: params.Damper, m_q, g, dt) -> DamperState:
    """Move the scheduled k_c at most kc_rate per second; never above kc_max.

    Falling is the lean-feedback loop's safe direction, rising its risky one (G grows with k_c),
    so the rule is asymmetric. While the estimate is settled the gain goes to the estimate's
    target. While it is not (after a drop or a pick-up the filter walks for several periods, and
    after a drop through light masses, whose target is high) the gain may only fall: towards the
    lower of the targets of the estimate and of the heavier of the estimate and the latest period
    (mass_estimate.heavier: a new heavy payload lowers the gain one period after it is lifted,
    before the filter follows), else it holds. The first step takes the estimate's target.
    """
    target = scheduled_kc_target(m_est_kg, payload_present, p, m_q, g)
    lower = jnp.minimum(target, scheduled_kc_target(m_heavy_kg, heavy_present, p, m_q, g))
    goal = jnp.where(settled, target, jnp.minimum(state.kc, lower))
    max_step = _f32(p.kc_rate) * _f32(dt)
    kc = jnp.where(jnp.isfinite(state.kc), state.kc + jnp.clip(goal - state.kc, -max_step, max_step), target)
    kc = jnp.clip(kc, _f32(p.kc_min), _f32(p.kc_max))
    return DamperState(fade_timer_s=state.fade_timer_s, fade_gain=state.fade_gain, kc=kc)


def gain(state: DamperState, p: params.Damper):
    """The k_c in use: the fixed p.kc (kc_mode 0, exactly) or the scheduled one (kc_mode 1)."""
    return jnp.where(_f32(p.kc_mode) > 0.5, state.kc, _f32(p.kc))


def step(state: DamperState, force_est_xy, amplitude_xy, enabled, p: params.Damper, m_q, dt):
    """One observer-rate step: advance the fade, return (state, (dphi, dtheta)).

    As in the fork, the fade gain multiplies the force before the clip (the clip bounds the
    faded angle). The output is exactly 0.0 when k_c == 0 or the control is off, even if the
    force estimate is NaN, so a passive rollout never depends on the observer.
    """
    state = fade_update(state, amplitude_xy, p, dt)
    force = _f32(force_est_xy) * state.fade_gain
    kc = gain(state, p)
    dphi, dtheta = correction_angles(force, kc, p.theta_max_rad, m_q)
    active = (kc != 0.0) & (_f32(enabled) > 0.5)
    dphi = jnp.where(active, dphi, 0.0)
    dtheta = jnp.where(active, dtheta, 0.0)
    return state, (dphi, dtheta)


def correction_quaternion(dphi, dtheta):
    """Unit quaternion (w, x, y, z) of euler (roll=dphi, pitch=dtheta, yaw=0), ZYX order.

    Same as ArduPilot's Quaternion::from_euler(roll, pitch, 0) (q = q_z(0) q_y(pitch) q_x(roll)),
    which the fork multiplies into the attitude target.
    """
    hr, hp = 0.5 * _f32(dphi), 0.5 * _f32(dtheta)
    cr, sr, cp, sp = jnp.cos(hr), jnp.sin(hr), jnp.cos(hp), jnp.sin(hp)
    return jnp.stack([cr * cp, sr * cp, cr * sp, -sr * sp], axis=-1)


def accel_offset_ne(dphi, dtheta, yaw, g):
    """(..., 2) North-East feed-forward acceleration [m/s^2] equivalent to the lean correction.

    A lean held at constant altitude accelerates the vehicle by g tan(angle): nose-down
    (dtheta < 0) forward, right roll (dphi > 0) to the right. Body forward/right are rotated to
    North/East by the yaw angle (heading, clockwise from North seen from above).
    """
    g = _f32(g)
    a_fwd = -g * jnp.tan(_f32(dtheta))
    a_right = g * jnp.tan(_f32(dphi))
    cy, sy = jnp.cos(_f32(yaw)), jnp.sin(_f32(yaw))
    return jnp.stack([cy * a_fwd - sy * a_right, sy * a_fwd + cy * a_right], axis=-1)
