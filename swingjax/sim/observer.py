"""The periodic-disturbance EKF of the paper (section II-C), as pure float32 functions.

Per horizontal body axis (rows X, Y) the state is x = [d, d_dot, c, omega] (an undamped
oscillator, its rate, a bias, the angular frequency) and the measurement is z = d + c.
`init(p)`, then `step(state, z, p)` every p.dt_s; read `freq_hz`, `amplitude`,
`force_estimate`. The robustness gates of the authors' fork (KeitaTK/Ardupilot-UmemotoLab,
libraries/AP_Observer/AP_Observer.cpp) are 0/1 fields of params.Observer, off by default
(then `step` is the plain EKF bit for bit). What follows the fork and what departs, the gates
and their measured behaviour: docs/models.md, "sim/observer.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim import params
from swingjax.sim.filters import Biquad, biquad_apply, biquad_init
from swingjax.sim.params import pytree_dataclass

# Index names of the per-axis state vector.
D, DD, C, W = 0, 1, 2, 3
_H = jnp.array([1.0, 0.0, 1.0, 0.0], jnp.float32)
_OMEGA_FLOOR = 1e-3  # rad/s, the fork's guard in the amplitude
_NIS_RATIO_MAX = 50.0  # the fork's clamp of the R inflation factor NIS / NIS_MAX
_REJECT_ABOVE_HOLD_N = 1e-3  # N, the fork keeps F_REJ at least this far above F_HOLD


@pytree_dataclass
class GateState:
    """Energy-gate state per axis (each leaf (2,), rows X, Y). Runs whatever gate_energy says."""
    fast: Biquad  # LowPassFilter2p of z at en_fast_hz
    slow: Biquad  # LowPassFilter2p of z at en_slow_hz
    power: jax.Array      # EMA of (fast - slow)^2 [N^2]
    trusted: jax.Array    # 1.0 while the band power says the swing is real (gate open)
    started: jax.Array    # 0.0 until the first sample has initialised filters and EMA


@pytree_dataclass
class ObserverState:
    x: jax.Array      # (2, 4) [d, d_dot, c, omega] per axis (rows X, Y)
    P: jax.Array      # (2, 4, 4) covariance per axis
    # (2,) 1.0 while the frequency update of that axis is frozen (amplitude below
    # amp_freeze_n, freq_online == 0, or a gate holds or rejects). Decided in the prediction
    # and used by the update that follows, so both halves of one step agree on it.
    hold: jax.Array
    # None only in states built by hand for `predict` / `update`; `init` always sets it.
    gate: GateState | None = None


def _f32(v):
    return jnp.asarray(v, jnp.float32)


def _on(flag):
    return _f32(flag) >= 0.5


def _hold_flag(x, p: params.Observer):
    """1.0 where omega must not be updated: not observable (small swing) or frozen mode."""
    amp = _amplitude_axis(x)
    frozen = (_f32(p.freq_online) < 0.5) | (amp < _f32(p.amp_freeze_n))
    return frozen.astype(jnp.float32)


def _gate_init() -> GateState:
    zero = jnp.zeros(2, jnp.float32)
    return GateState(fast=Biquad(d1=zero, d2=zero), slow=Biquad(d1=zero, d2=zero),
                     power=zero, trusted=zero, started=zero)


def init(p: params.Observer) -> ObserverState:
    """d = d_dot = c = 0, omega = clamp(w_init), P = p0 I, for unbatched p (vmap for a batch)."""
    w0 = jnp.clip(_f32(p.w_init_rad_s), _f32(p.w_min_rad_s), _f32(p.w_max_rad_s))
    x = jnp.zeros((2, 4), jnp.float32).at[:, W].set(w0)
    P = jnp.broadcast_to(_f32(p.p0) * jnp.eye(4, dtype=jnp.float32), (2, 4, 4))
    return ObserverState(x=x, P=P, hold=_hold_flag(x, p), gate=_gate_init())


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


def _predict_axis(x, P, p: params.Observer, gate_hold):
    """gate_hold: 1.0 where a gate holds or rejects this step (0.0 = the paper's EKF)."""
    dt = _f32(p.dt_s)
    w_min, w_max = _f32(p.w_min_rad_s), _f32(p.w_max_rad_s)
    hold = jnp.maximum(_hold_flag(x, p), gate_hold)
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


def _predict(state: ObserverState, p: params.Observer, gate_hold) -> ObserverState:
    x, P, hold = jax.vmap(_predict_axis, in_axes=(0, 0, None, 0))(state.x, state.P, p, gate_hold)
    return ObserverState(x=x, P=P, hold=hold, gate=state.gate)


def predict(state: ObserverState, p: params.Observer) -> ObserverState:
    """The paper's prediction (no gate holds); `step` is the gated predict + update."""
    return _predict(state, p, jnp.zeros(2, jnp.float32))


# ---------------------------------------------------------------------------------------------
# update


def _update_axis(x, P, hold, z, p: params.Observer, nis_gate, exclude_gate):
    """One axis. nis_gate / exclude_gate: bool, the NIS gate / the shared-omega exclusion on.

    Returns (x, P, skipped, omega_used): skipped = the NIS reject kept the prediction;
    omega_used = this axis's innovation updated omega (not held, skipped or excluded).
    """
    r_meas = _f32(p.r_meas)
    inn_max = _f32(p.inn_max_n)
    r = z - (x[D] + x[C])
    r_used = jnp.clip(r, -inn_max, inn_max)
    PHt = P @ _H
    S = _H @ PHt + r_meas
    # NIS gate: with the nominal R and the unclipped innovation, as the fork.
    nis = r * r / S
    nis_max = _f32(p.nis_max)
    inflate = nis_gate & (nis > nis_max)
    r_eff = jnp.where(inflate, r_meas * jnp.clip(nis / nis_max, 1.0, _NIS_RATIO_MAX), r_meas)
    S = jnp.where(inflate, _H @ PHt + r_eff, S)
    skipped = nis_gate & (nis > nis_max * jnp.maximum(_f32(p.rb_nis), 1.0))
    # Shared omega: an axis whose innovation is out of the clip range does not update it.
    hold = jnp.where(exclude_gate & (jnp.abs(r) > inn_max), 1.0, hold)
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
    P_new = IKH @ P @ IKH.T + r_eff * jnp.outer(K, K)
    P_new = 0.5 * (P_new + P_new.T)
    x_new = jnp.where(skipped, x, x_new)
    P_new = jnp.where(skipped, P, P_new)
    return x_new, P_new, skipped, (hold < 0.5) & ~skipped


def _update(state: ObserverState, z, p: params.Observer, nis_gate, exclude_gate):
    x, P, skipped, omega_used = jax.vmap(_update_axis, in_axes=(0, 0, 0, 0, None, None, None))(
        state.x, state.P, state.hold, z, p, nis_gate, exclude_gate)
    return ObserverState(x=x, P=P, hold=state.hold, gate=state.gate), skipped, omega_used


def update(state: ObserverState, z, p: params.Observer) -> ObserverState:
    """The paper's measurement update with z (2,) = horizontal disturbance force [N], body X, Y."""
    no = jnp.zeros((), bool)
    return _update(state, _f32(z), p, no, no)[0]


# ---------------------------------------------------------------------------------------------
# gates around the update (all jnp.where on traced flags; docs/models.md, "sim/observer.py")


def _energy_gate(g: GateState, z, p: params.Observer) -> GateState:
    """Advance the band filters, the EMA power and the hysteresis trust flag by one sample z (2,)."""
    dt = _f32(p.dt_s)
    fs_hz = 1.0 / dt
    fast_hz, slow_hz = _f32(p.en_fast_hz), _f32(p.en_slow_hz)
    started = g.started >= 0.5
    # ArduPilot's LowPassFilter2p starts in steady state on its first sample.
    pick = lambda a, b: jax.tree_util.tree_map(lambda u, v: jnp.where(started, u, v), a, b)
    fast = pick(g.fast, biquad_init(z, fast_hz, fs_hz))
    slow = pick(g.slow, biquad_init(z, slow_hz, fs_hz))
    fast, y_fast = biquad_apply(fast, z, fast_hz, fs_hz)
    slow, y_slow = biquad_apply(slow, z, slow_hz, fs_hz)
    proxy_sq = (y_fast - y_slow) ** 2
    alpha = 1.0 - jnp.exp(-dt / _f32(p.en_tau_s))
    power = jnp.where(started & jnp.isfinite(g.power), alpha * proxy_sq + (1.0 - alpha) * g.power, proxy_sq)
    on_n = _f32(p.en_on_n)
    off_n = jnp.minimum(_f32(p.en_off_n), on_n)
    trusted = jnp.where(g.trusted >= 0.5, power > off_n * off_n, power >= on_n * on_n)
    new = GateState(fast=fast, slow=slow, power=power, trusted=trusted.astype(jnp.float32),
                    started=jnp.ones_like(g.started))
    # NaN guard: a sample that would poison the filters (they never forget a NaN) is skipped.
    finite = jnp.isfinite(z)
    for leaf in jax.tree_util.tree_leaves(new):
        finite = finite & jnp.isfinite(leaf)
    keep_old = _on(p.gate_nan) & ~finite
    return jax.tree_util.tree_map(lambda old, nw: jnp.where(keep_old, old, nw), g, new)


def _nan_guard(x, P, x_before, p: params.Observer):
    """Per axis: where x or P is not finite, d = d_dot = c = 0, omega as before, P = p0 I."""
    finite = jnp.isfinite(x).all(axis=-1) & jnp.isfinite(P).all(axis=(-2, -1))
    reset = _on(p.gate_nan) & ~finite
    w = jnp.clip(x_before[:, W], _f32(p.w_min_rad_s), _f32(p.w_max_rad_s))
    x_reset = jnp.zeros_like(x).at[:, W].set(w)
    P_reset = jnp.broadcast_to(_f32(p.p0) * jnp.eye(4, dtype=jnp.float32), P.shape)
    return (jnp.where(reset[:, None], x_reset, x), jnp.where(reset[:, None, None], P_reset, P), reset)


def _share_omega(x, P, omega_used, p: params.Observer):
    """shared_w: both axes take the 1/P_ww-weighted mean of the participating axes' omega."""
    # The floor keeps a (theoretical) P_ww = 0 from giving inf / inf.
    weight = jnp.where(omega_used, 1.0 / jnp.maximum(P[:, W, W], 1e-30), 0.0)
    total = weight.sum()
    fused = jnp.where(omega_used, x[:, W], 0.0) @ weight / jnp.where(total > 0.0, total, 1.0)
    shared = _on(p.shared_w) & (total > 0.0)
    return x.at[:, W].set(jnp.where(shared, fused, x[:, W]))


def step(state: ObserverState, z, p: params.Observer) -> ObserverState:
    """One 100 Hz step with z (2,) [N]: gates, prediction, update (the fork's order)."""
    z = _f32(z)
    gate = _energy_gate(_gate_init() if state.gate is None else state.gate, z, p)
    energy_hold = _on(p.gate_energy) & (gate.trusted < 0.5)
    abs_z = jnp.abs(z)
    f_hold = _f32(p.f_hold_n)
    amp_hold = _on(p.gate_amp) & (abs_z <= f_hold)
    reject = _on(p.gate_amp) & (abs_z >= jnp.maximum(_f32(p.f_rej_n), f_hold + _REJECT_ABOVE_HOLD_N))
    zero_inject = energy_hold | amp_hold
    gate_hold = (zero_inject | reject).astype(jnp.float32)

    pred = _predict(ObserverState(x=state.x, P=state.P, hold=state.hold, gate=gate), p, gate_hold)
    z_used = jnp.where(zero_inject, 0.0, z)
    post, _, omega_used = _update(pred, z_used, p, _on(p.gate_nis), _on(p.shared_w))
    x = jnp.where(reject[:, None], pred.x, post.x)
    P = jnp.where(reject[:, None, None], pred.P, post.P)
    x, P, reset = _nan_guard(x, P, state.x, p)
    x = _share_omega(x, P, omega_used & ~reject & ~reset, p)
    return ObserverState(x=x, P=P, hold=pred.hold, gate=gate)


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
