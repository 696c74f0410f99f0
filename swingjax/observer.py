"""The periodic-disturbance EKF of the paper (section II-C), as pure float32 functions.

Per horizontal body axis (rows X, Y of every array) the state is x = [d, d_dot, c, omega]:
an undamped harmonic oscillator d (the pendulum part of the disturbance force, N), its rate,
a constant bias c (N) and the unknown angular frequency omega (rad/s). The measurement is the
horizontal disturbance force z = d + c. The two axes are independent filters (as in the
authors' fork: "no inter-axis frequency fusion"); the per-axis code is written once and
`jax.vmap`-ed over the axis dimension.

Where this follows the authors' onboard code (KeitaTK/Ardupilot-UmemotoLab,
libraries/AP_Observer/AP_Observer.cpp, the version with the output fade) and where not:
  followed   symplectic-Euler prediction; omega clamped to [w_min, w_max] before it is used in
             the prediction; Q added per step to the diagonal of P (not scaled by dt);
             H = [1, 0, 1, 0]; innovation clipped to +-inn_max for the state update only
             (S, K and P use the unclipped model); symmetrisation of P after the update;
             P0 = p0 I, d = d_dot = c = 0, omega = clamp(w_init) at init;
             amplitude sqrt(d^2 + (d_dot / max(omega, 1e-3))^2); force d + t_pred d_dot + c.
  changed    F is the exact Jacobian of the symplectic map (the fork's F has the first row of
             the explicit-Euler Jacobian, see `jacobian`); Joseph-form covariance update
             instead of (I - K H) P (see `update`); omega also clamped after the update (the
             fork's gated version does this, the fade version only clamps at the next predict).
  added      the frequency freeze below `amp_freeze_n` (the paper, II-C: "freezing the state
             update" when d ~ 0). The fade version of the fork has no freeze at all; its
             earlier "gated" version held omega when |z| <= EKF_FHOLD or an energy gate was
             closed, by zeroing K[omega], not adding Q_W and keeping omega. We gate on the
             estimated amplitude instead, as the brief of this package asks, and keep the rest
             of that mechanism (K[omega] = 0, no Q_W while held).
  omitted    the fork's skip of an update when S is not finite or |S| < 1e-6 (S >= r_meas > 0
             here by validation), dt measured from the clock (fixed p.dt_s here).

Behaviour of the fork's code defaults worth knowing (measured in tests/test_observer.py):
EKF_Q_D, Q_DD, Q_C (~1e-11) are below the float32 resolution of P once P is above ~1e-4, so
they act as zero: d, d_dot and c get infinite memory and their gains decay like 1/k. With the
0.7 N innovation clip the amplitude estimate of a 3 N swing is still ~40 % low after 15 s and
c keeps the bias it picked up in the first second. The Q values in the authors' flight
parameter script are exactly 1e9 times the code defaults and do not have this lag.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax import params
from swingjax.params import pytree_dataclass

# Index names of the per-axis state vector.
D, DD, C, W = 0, 1, 2, 3
_H = jnp.array([1.0, 0.0, 1.0, 0.0], jnp.float32)
_OMEGA_FLOOR = 1e-3  # rad/s, the fork's guard in the amplitude


@pytree_dataclass
class ObserverState:
    x: jax.Array      # (2, 4) [d, d_dot, c, omega] per axis (rows X, Y)
    P: jax.Array      # (2, 4, 4) covariance per axis
    # (2,) 1.0 while the frequency update of that axis is frozen (amplitude below
    # amp_freeze_n, or freq_online == 0). Decided in `predict` from the state it is given and
    # used by the `update` that follows, so both halves of one step agree on it.
    hold: jax.Array


def _f32(v):
    return jnp.asarray(v, jnp.float32)


def _hold_flag(x, p: params.Observer):
    """1.0 where omega must not be updated: not observable (small swing) or frozen mode."""
    amp = _amplitude_axis(x)
    frozen = (_f32(p.freq_online) < 0.5) | (amp < _f32(p.amp_freeze_n))
    return frozen.astype(jnp.float32)


def init(p: params.Observer) -> ObserverState:
    """d = d_dot = c = 0, omega = clamp(w_init), P = p0 I, for unbatched p (vmap for a batch)."""
    w0 = jnp.clip(_f32(p.w_init_rad_s), _f32(p.w_min_rad_s), _f32(p.w_max_rad_s))
    x = jnp.zeros((2, 4), jnp.float32).at[:, W].set(w0)
    P = jnp.broadcast_to(_f32(p.p0) * jnp.eye(4, dtype=jnp.float32), (2, 4, 4))
    return ObserverState(x=x, P=P, hold=_hold_flag(x, p))


# ---------------------------------------------------------------------------------------------
# prediction


def transition(x, dt, w_min, w_max):
    """The symplectic-Euler map of the paper, eq. (state_transition), for one axis (4,)."""
    d, d_dot, c, w = x[D], x[DD], x[C], jnp.clip(x[W], w_min, w_max)
    d_dot_k = d_dot - dt * w * w * d          # velocity first ...
    d_k = d + dt * d_dot_k                    # ... then position with the NEW velocity
    return jnp.stack([d_k, d_dot_k, c, w])


def jacobian(x, dt):
    """Exact Jacobian of `transition` at x (omega inside its clamp range).

    Substituting d_dot_k into d_k gives d_k = (1 - dt^2 w^2) d + dt d_dot, so
        dd_k/d(d, d_dot, c, w)     = [1 - dt^2 w^2, dt, 0, -2 dt^2 w d]
        dd_dot_k/d(d, d_dot, c, w) = [-dt w^2,       1,  0, -2 dt w d]
    This is exactly the matrix the paper prints (eq. jacobian); the paper is consistent
    with its own map. The authors' C++ code is not: its F has first row [1, dt, 0, 0], the
    first row of the *explicit*-Euler Jacobian, i.e. it drops the -dt^2 w^2 and -2 dt^2 w d
    terms (relative size dt^2 w^2 ~ 1.4e-3 at 0.6 Hz, 100 Hz). We use the exact Jacobian
    because it is the linearisation of the map we actually propagate the mean with, and a
    test checks it against jax.jacfwd(transition). Outside [w_min, w_max] the clamp makes
    the true derivative w.r.t. omega zero; we keep the in-range formula there (the state is
    re-clamped after every update, so it is never outside).
    """
    d, w = x[D], x[W]
    z = jnp.zeros_like(d)
    one = jnp.ones_like(d)
    return jnp.stack([
        jnp.stack([1.0 - dt * dt * w * w, dt * one, z, -2.0 * dt * dt * w * d]),
        jnp.stack([-dt * w * w, one, z, -2.0 * dt * w * d]),
        jnp.stack([z, z, one, z]),
        jnp.stack([z, z, z, one]),
    ])


def _predict_axis(x, P, p: params.Observer):
    dt = _f32(p.dt_s)
    w_min, w_max = _f32(p.w_min_rad_s), _f32(p.w_max_rad_s)
    hold = _hold_flag(x, p)
    online = (_f32(p.freq_online) >= 0.5).astype(jnp.float32)
    xc = x.at[W].set(jnp.clip(x[W], w_min, w_max))
    F = jacobian(xc, dt)
    # Frozen mode: omega is a known parameter, not a state. Cut its column out of F so its
    # (initial, meaningless) variance does not leak into d and d_dot; with P0 diagonal the
    # omega row/column of P then stays exactly [0, 0, 0, p0] and the (d, d_dot, c) block is a
    # plain 3-state Kalman filter.
    F = F.at[D, W].multiply(online).at[DD, W].multiply(online)
    # Q_W only while omega is being estimated (as the fork's gated version), so a held or
    # frozen omega does not accumulate variance that would kick it once the hold ends.
    q = jnp.stack([_f32(p.q_d), _f32(p.q_dd), _f32(p.q_c), _f32(p.q_w) * (1.0 - hold)])
    P_pred = F @ P @ F.T + jnp.diag(q)
    return transition(xc, dt, w_min, w_max), 0.5 * (P_pred + P_pred.T), hold


def predict(state: ObserverState, p: params.Observer) -> ObserverState:
    x, P, hold = jax.vmap(_predict_axis, in_axes=(0, 0, None))(state.x, state.P, p)
    return ObserverState(x=x, P=P, hold=hold)


# ---------------------------------------------------------------------------------------------
# update


def _update_axis(x, P, hold, z, p: params.Observer):
    r_meas = _f32(p.r_meas)
    inn_max = _f32(p.inn_max_n)
    r = z - (x[D] + x[C])
    r_used = jnp.clip(r, -inn_max, inn_max)
    PHt = P @ _H
    S = _H @ PHt + r_meas
    K = PHt / S
    # Frequency freeze: zero the omega gain (a Schmidt / "consider" update: omega keeps its
    # value and variance, the d, d_dot, c gains are unchanged). The cross covariances of
    # omega are still updated below, correctly for this suboptimal gain, by the Joseph form.
    K = K.at[W].multiply(1.0 - hold)
    x_new = x + K * r_used
    x_new = x_new.at[W].set(jnp.clip(x_new[W], _f32(p.w_min_rad_s), _f32(p.w_max_rad_s)))
    # Joseph form (I-KH) P (I-KH)^T + K R K^T: it is the covariance of ANY gain (we use a
    # masked one when frozen, for which (I-KH)P is simply wrong), and it is a sum of a
    # congruence of P and a PSD term, so rounding cannot make it indefinite the way the
    # difference P - K H P can in float32 once Q_D, Q_C (~1e-11) are below the resolution of
    # P and P decays towards singular. The final symmetrisation removes the asymmetric
    # rounding of the two matrix products (the fork symmetrises too).
    IKH = jnp.eye(4, dtype=jnp.float32) - K[:, None] * _H[None, :]
    P_new = IKH @ P @ IKH.T + r_meas * jnp.outer(K, K)
    return x_new, 0.5 * (P_new + P_new.T)


def update(state: ObserverState, z, p: params.Observer) -> ObserverState:
    """Measurement update with z (2,) = horizontal disturbance force [N], body X and Y."""
    z = _f32(z)
    x, P = jax.vmap(_update_axis, in_axes=(0, 0, 0, 0, None))(state.x, state.P, state.hold, z, p)
    return ObserverState(x=x, P=P, hold=state.hold)


def step(state: ObserverState, z, p: params.Observer) -> ObserverState:
    return update(predict(state, p), z, p)


# ---------------------------------------------------------------------------------------------
# outputs


def _amplitude_axis(x):
    w = jnp.maximum(x[..., W], _OMEGA_FLOOR)
    return jnp.sqrt(x[..., D] ** 2 + (x[..., DD] / w) ** 2)


def amplitude(state: ObserverState):
    """(2,) estimated oscillation amplitude sqrt(d^2 + (d_dot/omega)^2) [N] (excludes c)."""
    return _amplitude_axis(state.x)


def force_estimate(state: ObserverState, pred_time_s):
    """(2,) d + t_pred d_dot + c [N], the fork's first-order look-ahead (PRED_TIME)."""
    x = state.x
    return x[..., D] + _f32(pred_time_s) * x[..., DD] + x[..., C]


def freq_hz(state: ObserverState):
    return state.x[..., W] / (2.0 * jnp.pi)
