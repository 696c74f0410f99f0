"""Payload mass from hover thrust, as an onboard script can know it.

Over whole swing periods (2 pi / omega of the observer) the mean world-down component of the
observer's disturbance F_dist is m_L g. `init()`, then `step(...)` per 100 Hz sample; `present`,
`heavier` and `settled` say what the damper's gain schedule may do with the estimate. Gates,
filter and settling rule (the Damper fields mest_*): docs/models.md, "sim/mass_estimate.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim import frames
from swingjax.sim.params import Damper, pytree_dataclass


def _f32(v):
    return jnp.asarray(v, jnp.float32)


@pytree_dataclass
class MassState:
    sum_kg: jax.Array       # sum of the per-sample mass over the current period
    sum_az_m_s2: jax.Array  # sum of the vertical acceleration (down) over the current period
    n: jax.Array            # samples in the current period
    elapsed_s: jax.Array    # time summed in the current period
    m_est_kg: jax.Array     # filtered payload mass
    periods: jax.Array      # accepted periods so far
    m_period_kg: jax.Array  # mean mass of the latest accepted period
    agree: jax.Array        # accepted periods in a row that agreed with the estimate before them


def init() -> MassState:
    z = jnp.zeros((), jnp.float32)
    return MassState(sum_kg=z, sum_az_m_s2=z, n=z, elapsed_s=z, m_est_kg=z, periods=z, m_period_kg=z, agree=z)


def sample(throttle, accel_frd, quat, k_scale_kg, k_offset_kg, m_q_kg, g_m_s2):
    """(mass [kg], vertical acceleration down [m/s^2], cos tilt) of one sample, unfiltered."""
    accel_frd = _f32(accel_frd)
    thrust_n = (_f32(k_scale_kg) * _f32(throttle) + _f32(k_offset_kg)) * _f32(g_m_s2)
    down = frames.quat_to_matrix(_f32(quat))[..., 2, :]  # body -> earth-down row
    # F_dist = m_Q f_IMU + T e_z (sensors.disturbance_force), projected on earth-down.
    f_down = _f32(m_q_kg) * jnp.sum(down * accel_frd, axis=-1) + down[..., 2] * thrust_n
    mass = f_down / _f32(g_m_s2)
    a_down = jnp.sum(down * accel_frd, axis=-1) + _f32(g_m_s2)
    return mass, a_down, down[..., 2]


def step(s: MassState, throttle, thr_age_s, accel_frd, quat, omega_rad_s, k_scale_kg, k_offset_kg,
         m_q_kg, g_m_s2, p: Damper, dt) -> MassState:
    """One observer-rate step (scalar state; vmap for batches)."""
    dt = _f32(dt)
    mass, a_down, cos_tilt = sample(throttle, accel_frd, quat, k_scale_kg, k_offset_kg, m_q_kg, g_m_s2)
    omega = _f32(omega_rad_s)
    valid = (jnp.isfinite(mass) & jnp.isfinite(a_down) & jnp.isfinite(omega) & (omega > 0.0)
             & (_f32(thr_age_s) <= _f32(p.mest_stale_s))
             & (_f32(throttle) >= _f32(p.mest_thr_min))
             & (cos_tilt >= jnp.cos(_f32(p.mest_tilt_max_rad))))
    # Invalid inputs must not reach the sums even through a where's unused branch (NaN * 0).
    mass = jnp.where(valid, mass, 0.0)
    a_down = jnp.where(valid, a_down, 0.0)
    sum_kg = jnp.where(valid, s.sum_kg + mass, 0.0)
    sum_az = jnp.where(valid, s.sum_az_m_s2 + a_down, 0.0)
    n = jnp.where(valid, s.n + 1.0, 0.0)
    elapsed = jnp.where(valid, s.elapsed_s + dt, 0.0)
    period_s = 2.0 * jnp.pi / jnp.where(valid, omega, 1.0)
    done = valid & (elapsed >= period_s - 0.5 * dt)
    n_safe = jnp.maximum(n, 1.0)
    m_period = sum_kg / n_safe
    accept = done & (jnp.abs(sum_az / n_safe) <= _f32(p.mest_acc_max_m_s2))
    alpha = jnp.where(s.periods > 0.0, elapsed / (elapsed + _f32(p.mest_tau_s)), 1.0)
    m_est = jnp.where(accept, s.m_est_kg + alpha * (m_period - s.m_est_kg), s.m_est_kg)
    band = _f32(p.mest_settle_kg) + _f32(p.mest_settle_rel) * jnp.abs(s.m_est_kg)
    agrees = (s.periods > 0.0) & (jnp.abs(m_period - s.m_est_kg) <= band)
    agree = jnp.where(accept, jnp.where(agrees, s.agree + 1.0, 0.0), s.agree)
    return MassState(
        sum_kg=jnp.where(done, 0.0, sum_kg), sum_az_m_s2=jnp.where(done, 0.0, sum_az),
        n=jnp.where(done, 0.0, n), elapsed_s=jnp.where(done, 0.0, elapsed),
        m_est_kg=m_est, periods=s.periods + accept.astype(jnp.float32),
        m_period_kg=jnp.where(accept, m_period, s.m_period_kg), agree=agree)


def present(s: MassState, p: Damper):
    """A payload is hanging from the vehicle (estimated, at least mest_lift_kg)."""
    return (s.periods > 0.0) & (s.m_est_kg >= _f32(p.mest_lift_kg))


def settled(s: MassState, p: Damper):
    """The estimate has caught up with the period masses (docs/models.md, "sim/mass_estimate.py")."""
    return s.agree >= _f32(p.mest_settle_n)


def heavier(s: MassState, p: Damper):
    """(mass, present) of the heavier of the estimate and the latest accepted period: the one
    that asks for the lower gain, which the schedule may follow before the estimate settles."""
    m = jnp.maximum(s.m_est_kg, s.m_period_kg)
    return m, (s.periods > 0.0) & (m >= _f32(p.mest_lift_kg))


def replay(throttle, thr_age_s, accel_frd, quat, omega_rad_s, k_scale_kg, k_offset_kg, m_q_kg, g_m_s2,
           p: Damper, dt):
    """The estimator over a recorded series (leading axis = time): returns (m_est_kg, present) per sample.

    The same step as onboard, for flight logs and tests; `omega_rad_s` may be a scalar.
    """
    n = jnp.shape(throttle)[0]
    omega = jnp.broadcast_to(_f32(omega_rad_s), (n,))
    age = jnp.broadcast_to(_f32(thr_age_s), (n,))

    def body(s, x):
        u, a, acc, q, w = x
        s = step(s, u, a, acc, q, w, k_scale_kg, k_offset_kg, m_q_kg, g_m_s2, p, dt)
        return s, (s.m_est_kg, present(s, p))

    _, out = jax.lax.scan(body, init(), (_f32(throttle), age, _f32(accel_frd), _f32(quat), omega))
    return out
