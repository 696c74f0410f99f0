"""The authors' earlier observer: a recursive least-squares fit of F = A sin(wt) + B cos(wt) + C
per body axis at a fixed w, as pure float32 functions (gymnax style).

`init(p)`, then `step(state, f_meas, p)` every p.dt_s with the measured disturbance force
f_meas (3,) [N] (body FRD, sensors.disturbance_force); read `force_estimate(state, p,
pred_time_s)` (the fit evaluated PRED_TIME ahead, zeroed below the force threshold; the
plain fit is `fitted_force`),
`amplitude(state)` (sqrt(A^2 + B^2)) and `freq_hz(p)` (the fixed w). p is params.Observer
(kind, rls_*). The firmware this follows (KeitaTK/Ardupilot-UmemotoLab, AP_Observer of
January 2026), what is left out and why: docs/models.md, "sim/rls_observer.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim import params
from swingjax.sim.filters import Biquad, biquad_apply, biquad_init
from swingjax.sim.params import pytree_dataclass

N_AXES = 3       # X, Y, Z: the firmware fits all three; Z enters only the force threshold
# AP_Observer.h constants of the RLS era: the forgetting factor and every element of P are
# clamped to these ranges; an update whose denominator is below DENOMINATOR_MIN is skipped.
LAMBDA_MIN, LAMBDA_MAX = 0.9, 0.9999
COV_MIN, COV_MAX = 0.001, 1000.0
DENOMINATOR_MIN = 1e-12


@pytree_dataclass
class RLSState:
    theta: jax.Array   # (3, 3) [A, B, C] per axis X, Y, Z [N]
    P: jax.Array       # (3, 3, 3) covariance per axis
    n: jax.Array       # () int32 samples fitted since the reset; the last one's time is (n - 1) dt
    filt: Biquad       # LowPassFilter2p state per axis (used when rls_filt_cutoff_hz > 0)


def _f32(v):
    return jnp.asarray(v, jnp.float32)


def _omega(p: params.Observer):
    return _f32(2.0 * jnp.pi) * _f32(p.rls_freq_hz)


def init(p: params.Observer) -> RLSState:
    """theta = 0, P = RLS_COV_INIT I (clamped), the clock at zero: the firmware's rls_init()."""
    p0 = jnp.clip(_f32(p.rls_cov_init), COV_MIN, COV_MAX)
    zero = jnp.zeros(N_AXES, jnp.float32)
    return RLSState(theta=jnp.zeros((N_AXES, 3), jnp.float32),
                    P=jnp.broadcast_to(p0 * jnp.eye(3, dtype=jnp.float32), (N_AXES, 3, 3)),
                    n=jnp.zeros((), jnp.int32), filt=Biquad(d1=zero, d2=zero))


def regressor(t_s, p: params.Observer):
    """[sin(w t), cos(w t), 1] at time t [s] since the reset."""
    phase = _omega(p) * _f32(t_s)
    return jnp.stack([jnp.sin(phase), jnp.cos(phase), jnp.ones_like(phase)])


def _update_axis(theta, P, x, y, lam):
    """One exponentially weighted RLS update of one axis, with the firmware's element clamp."""
    e = y - x @ theta
    Px = P @ x
    den = lam + x @ Px
    K = Px / den
    # (P - K (P x)^T) / lambda, then every element (off-diagonals too) into [COV_MIN, COV_MAX]:
    # the clamp keeps P from shrinking below 0.001 anywhere, a floor on the gain.
    P_new = jnp.clip((P - K[:, None] * Px[None, :]) / lam, COV_MIN, COV_MAX)
    skip = jnp.abs(den) < DENOMINATOR_MIN
    return jnp.where(skip, theta, theta + K * e), jnp.where(skip, P, P_new)


def _filtered(state: RLSState, f, p: params.Observer):
    """The measured force through LowPassFilter2p at rls_filt_cutoff_hz (0: straight through)."""
    cutoff = _f32(p.rls_filt_cutoff_hz)
    on = cutoff > 0.0
    safe = jnp.where(on, cutoff, 1.0)   # keeps the unused branch finite
    fs = 1.0 / _f32(p.dt_s)
    first = state.n == 0
    start = biquad_init(f, safe, fs)
    s0 = jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), start, state.filt)
    s1, y = biquad_apply(s0, f, safe, fs)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(on, a, b), s1, state.filt), jnp.where(on, y, f)


def step(state: RLSState, f_meas, p: params.Observer):
    """Fit one 100 Hz sample f_meas (3,) [N]. Returns (state, fitted force at this sample (3,))."""
    filt, y = _filtered(state, _f32(f_meas), p)
    lam = jnp.clip(_f32(p.rls_lambda), LAMBDA_MIN, LAMBDA_MAX)
    x = regressor(state.n.astype(jnp.float32) * _f32(p.dt_s), p)
    theta, P = jax.vmap(_update_axis, in_axes=(0, 0, None, 0, None))(state.theta, state.P, x, y, lam)
    new = RLSState(theta=theta, P=P, n=state.n + 1, filt=filt)
    return new, theta @ x


def _last_sample_time(state: RLSState, p: params.Observer):
    return (jnp.maximum(state.n, 1) - 1).astype(jnp.float32) * _f32(p.dt_s)


def fitted_force(state: RLSState, p: params.Observer, ahead_s):
    """(3,) the fit at the last sample's time + ahead_s [N]: A sin(w(t+a)) + B cos(w(t+a)) + C."""
    return state.theta @ regressor(_last_sample_time(state, p) + _f32(ahead_s), p)


def force_estimate(state: RLSState, p: params.Observer, pred_time_s):
    """(3,) the force the correction is computed from: the fit PRED_TIME ahead [N], all three
    axes zero while its norm (Z included) is below rls_force_th_n (the firmware's FORCE_THRESHOLD
    deadband in calculate_correction_from_force)."""
    f = fitted_force(state, p, pred_time_s)
    return jnp.where(jnp.linalg.norm(f) < _f32(p.rls_force_th_n), 0.0, f)


def amplitude(state: RLSState):
    """(3,) fitted oscillation amplitude sqrt(A^2 + B^2) [N] (excludes C)."""
    return jnp.sqrt(state.theta[:, 0] ** 2 + state.theta[:, 1] ** 2)


def freq_hz(p: params.Observer):
    """The fit's fixed frequency [Hz] (the EKF's estimated one has its place in the traces)."""
    return _f32(p.rls_freq_hz)
