"""Tests of the periodic-disturbance EKF (swingjax/sim/observer.py).

Every jitted function is built once per module (fixtures); shapes are kept to a few
(batch, 1500 steps) and one 180000-step run.

About the convergence tests. The brief asked: from w_init = 0.6 Hz, with z = 3 sin(wt) + 0.5 +
noise (sd 1-2 N), the frequency within 1 % and c within 5 % in under 15 s. What is true:
  * c within 5 % (0.025 N) in 15 s is impossible for ANY estimator at noise sd >= 1 N: the
    Cramer-Rao bound of a constant in white noise is sd/sqrt(N) = 0.026 N (sd 1) and 0.039 N
    (sd 1.5) for N = 1500 samples. We test c against 5 x that bound instead (a good filter
    with an initial transient sits at ~2-4 x; the authors' defaults reach ~8 x, how far
    depends on the phase the swing starts with).
  * With the authors' defaults (Q_W 5e-4, EKF_INN_MAX 0.7 N, Q_C ~ 0) the frequency meets the
    paper's own criterion (within +-5 %, held) well inside 15 s, but does not hold the 1 % band
    within 15 s in every case (the ~0.6 %/step random walk Q_W allows keeps it jittering by
    ~1-2 %), and c is still up to 40-65 % off at 15 s at any noise level (29 % at sd 0.3 N) when
    the swing starts at phase 0: it is a bias, not noise. Cause: with Q_C ~ 0 the c variance collapses like 1/k, so c is a running
    mean since reset; in the first second d and c are indistinguishable (equal P0, H = [1,0,1,0])
    and part of the first half-wave is taken up by c (most when the swing starts at phase 0); the 0.7 N innovation clip then limits how fast
    the amplitude estimate can build up (noise-free, 2.5 of 3 N after 15 s) while P shrinks as
    if every innovation had been used in full, so the early error is locked in.
  * With Q_W = 2e-5 and EKF_INN_MAX = 3 N (everything else the authors') the 1 % band is
    reached and held within 15 s (observed <= 13.3 s over 48 axis-runs, median ~6 s), and c is
    within 5 x the Cramer-Rao bound (observed <= 4.1 x).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reference_observer import ReferenceObserver
from swingjax.sim import observer as ob
from swingjax.sim import params

T = 1500          # 15 s at 100 Hz, the one trace length used by most tests
DT = 0.01
A_N, C_N = 3.0, 0.5
FREQS = (0.45, 0.6, 0.8)
SEEDS = (0, 1, 2, 3)   # noise seeds per frequency: 12 rollouts x 2 axes


def stack(ps):
    """A list of Observer params -> one Observer whose leaves carry a leading batch axis."""
    return jax.tree_util.tree_map(lambda *v: jnp.asarray(v, jnp.float32), *ps)


def swing(f_hz, sd, seed, n=T, amp=A_N, bias=C_N):
    """(n, 2) z: X = amp sin(w t) + bias + noise, Y = amp sin(w t + 1) + bias + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1) * DT
    w = 2 * np.pi * f_hz
    clean = np.stack([np.sin(w * t), np.sin(w * t + 1.0)], axis=1) * amp + bias
    return (clean + rng.normal(0.0, sd, (n, 2))).astype(np.float32)


@pytest.fixture(scope="module")
def run():
    """jit(vmap(scan)): (zs (B, n, 2), p batched) -> (x trace (B, n, 2, 4), final state)."""
    def one(zs, p):
        def body(s, z):
            s = ob.step(s, z, p)
            return s, s.x
        final, xs = jax.lax.scan(body, ob.init(p), zs)
        return xs, final
    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def predict_j():
    return jax.jit(ob.predict)


@pytest.fixture(scope="module")
def update_j():
    return jax.jit(ob.update)


def last_exit_s(rel_err, tol):
    """Time [s] after which |rel_err| stays <= tol (trace axis last); T*DT if never."""
    out = np.abs(rel_err) > tol
    n = out.shape[-1]
    last = n - np.argmax(out[..., ::-1], axis=-1)
    return np.where(out.any(axis=-1), last, 0) * DT


def convergence_cases(run, p, sd, seeds):
    cases = [(f, s) for f in FREQS for s in seeds]
    zs = np.stack([swing(f, sd, s) for f, s in cases])
    xs, _ = run(jnp.asarray(zs), stack([p] * len(cases)))
    xs = np.asarray(xs)                                      # (B, T, 2, 4)
    f_true = np.array([f for f, _ in cases])[:, None, None]
    f_err = np.moveaxis(xs[..., 3] / (2 * np.pi), 1, -1) / f_true - 1.0   # (B, 2, T)
    c_err = xs[:, -1, :, 2] - C_N                                           # (B, 2)
    return f_err, c_err


def test_default_settings_meet_the_papers_convergence_criterion(run):
    # The paper's criterion: within +-5 % of the true frequency and staying there (it reports
    # 8.24 s at L = 1.04 m with these settings). Observed here: <= 6.1 s; error at 15 s <= 2.3 %
    # (so not the brief's 1 %, see the module docstring).
    p = params.Observer()
    f_err, _ = convergence_cases(run, p, sd=1.5, seeds=SEEDS)
    assert last_exit_s(f_err, 0.05).max() < 10.0
    assert np.abs(f_err[..., -1]).max() < 0.03


def test_frequency_within_1pct_and_bias_near_the_cramer_rao_bound(run):
    p = params.replace(params.Observer(), q_w=2e-5, inn_max_n=3.0)
    sd = 1.5
    f_err, c_err = convergence_cases(run, p, sd=sd, seeds=SEEDS)
    t1 = last_exit_s(f_err, 0.01)
    assert t1.max() < 15.0, t1
    crb = sd / np.sqrt(T)
    assert np.abs(c_err).max() < 5.0 * crb, c_err
    # The same bound is far out of reach with the authors' EKF_INN_MAX = 0.7 N (see the module
    # docstring): this is what makes the bound a real test.
    f_err0, c_err0 = convergence_cases(run, params.Observer(), sd=sd, seeds=SEEDS)
    assert np.abs(c_err0).max() > 5.0 * crb


def test_no_excitation_does_not_move_omega(run):
    p = params.Observer()
    zs = np.random.default_rng(5).normal(0.0, 0.1, (2, T, 2)).astype(np.float32)
    frozen_by_amp = p
    no_threshold = params.replace(p, amp_freeze_n=0.0)
    xs, _ = run(jnp.asarray(zs), stack([frozen_by_amp, no_threshold]))
    w = np.asarray(xs)[..., 3]
    w0 = np.float32(p.w_init_rad_s)
    assert np.all(w[0] == w0)                  # held exactly by the amplitude threshold
    assert np.abs(w[1] - w0).max() > 5e-3      # without it, noise alone drags omega


def test_frozen_mode_holds_omega_and_amplitude_build_up(run):
    # Frozen mode (the paper's gain-damping experiment): omega is a parameter. With the
    # authors' code-default Q_D, Q_DD, Q_C (~1e-11, below float32 resolution of P) the 3-state
    # filter has infinite memory and, with the 0.7 N clip, the amplitude estimate of a 3 N
    # swing is still ~40 % low after 15 s. The Q values of the authors' flight parameter
    # script (exactly 1e9 times the code defaults) track it to a few percent.
    base = params.replace(params.Observer(), freq_online=0.0, w_init_rad_s=2 * np.pi * 0.5)
    flight_q = params.replace(base, q_d=9.5367432e-3, q_dd=2.3841858e-3, q_c=4.7683716e-3)
    z = swing(0.5, 1.5, 3)
    xs, final = run(jnp.asarray(np.stack([z, z])), stack([base, flight_q]))
    xs = np.asarray(xs)
    assert np.all(xs[..., 3] == np.float32(base.w_init_rad_s))
    P = np.asarray(final.P)
    assert np.all(P[..., 3, :3] == 0.0) and np.all(P[..., 3, 3] == np.float32(base.p0))
    amp = np.asarray(ob.amplitude(final))                      # (2 runs, 2 axes)
    assert np.all(amp[0] < 0.8 * A_N), amp                     # code defaults: lags
    assert np.all(np.abs(amp[1] - A_N) < 0.1 * A_N), amp       # flight-script Q: tracks


def test_spike_moves_omega_no_more_than_the_clipped_innovation(run, predict_j, update_j):
    p = params.Observer()
    _, final = run(jnp.asarray(swing(0.6, 1.5, 7)[None]), stack([p]))
    s = jax.tree_util.tree_map(lambda a: a[0], final)
    s_pred = predict_j(s, p)
    assert np.all(np.asarray(s_pred.hold) == 0.0)            # omega is being estimated
    P = np.asarray(s_pred.P, np.float64)
    H = np.array([1.0, 0.0, 1.0, 0.0])
    K_w = (P @ H)[:, 3] / (H @ P @ H + p.r_meas)             # (2,) omega gains
    z = np.asarray(s_pred.x[:, 0] + s_pred.x[:, 2]) + 100.0   # a 100 N spike on both axes
    s_new = update_j(s_pred, jnp.asarray(z, jnp.float32), p)
    dw = np.asarray(s_new.x[:, 3], np.float64) - np.asarray(s_pred.x[:, 3], np.float64)
    bound = np.abs(K_w) * p.inn_max_n
    assert np.all(np.abs(dw) <= bound * (1 + 1e-4) + 1e-6), (dw, bound)
    assert np.all(np.abs(dw) >= 0.5 * bound)                  # the clip, not luck, bounds it
    assert np.all(np.abs(K_w) * 100.0 > 50 * bound)           # unclipped it would be 140x


@pytest.mark.slow
def test_thirty_minutes_float32_stays_finite_symmetric_positive_definite(run):
    n = 180_000
    rng = np.random.default_rng(11)
    t = np.arange(1, n + 1) * DT
    # a swing that comes and goes (so the amplitude freeze switches many times), plus noise
    env = (np.sin(2 * np.pi * t / 300.0) > 0).astype(np.float64)
    z = np.stack([3.0 * env * np.sin(2 * np.pi * 0.5 * t) + 0.5,
                  2.0 * np.sin(2 * np.pi * 0.7 * t) - 0.3], axis=1)
    z = (z + rng.normal(0.0, 1.5, (n, 2))).astype(np.float32)
    online, frozen = params.Observer(), params.replace(params.Observer(), freq_online=0.0)
    xs, final = run(jnp.asarray(np.stack([z, z])), stack([online, frozen]))
    assert np.isfinite(np.asarray(xs)).all()
    P = np.asarray(final.P, np.float64)                       # (2 runs, 2 axes, 4, 4)
    assert np.abs(P - np.swapaxes(P, -1, -2)).max() <= 1e-6 * np.abs(P).max()
    eig = np.linalg.eigvalsh(P)
    assert (eig > 0).all(), eig
    # and it still knows the frequency of the axis that kept swinging
    assert abs(float(final.x[0, 1, 3]) / (2 * np.pi * 0.7) - 1) < 0.02


def test_float32_matches_float64_reference(run):
    z = np.concatenate([swing(0.5, 1.5, 21)[:, :1], swing(0.75, 1.5, 22, amp=2.0)[:, 1:]], axis=1)
    cases = [params.Observer(), params.replace(params.Observer(), freq_online=0.0)]
    xs, _ = run(jnp.asarray(np.stack([z, z])), stack(cases))
    xs = np.asarray(xs, np.float64)
    for i, p in enumerate(cases):
        ref = ReferenceObserver(p).run(z)
        err = np.abs(xs[i] - ref).max(axis=(0, 1))     # per state, over time and axes
        # observed: ~2e-5 N, 8e-5 N/s, 2e-6 N, 7e-6 rad/s
        assert err[0] < 1e-3 and err[2] < 1e-3, err    # d, c [N]
        assert err[1] < 5e-3, err                      # d_dot [N/s]
        assert err[3] < 2e-4, err                      # omega [rad/s]


def test_jacobian_is_exact_and_equals_the_papers(predict_j):
    dt = 0.01
    rng = np.random.default_rng(0)
    jac = jax.jit(jax.jacfwd(lambda x: ob.transition(x, dt, 2.1991, 5.7180)))
    for _ in range(5):
        d, dd, c = rng.normal(0, 3, 3)
        w = rng.uniform(2.3, 5.6)
        x = jnp.asarray([d, dd, c, w], jnp.float32)
        F = np.asarray(ob.jacobian(x, dt), np.float64)
        np.testing.assert_allclose(F, np.asarray(jac(x)), rtol=1e-5, atol=1e-7)
        paper = np.array([[1 - dt**2 * w**2, dt, 0, -2 * dt**2 * w * d],
                          [-dt * w**2, 1, 0, -2 * dt * w * d],
                          [0, 0, 1, 0], [0, 0, 0, 1]])
        np.testing.assert_allclose(F, paper, rtol=1e-5, atol=1e-7)
        # the authors' C++ F keeps the explicit-Euler first row [1, dt, 0, 0]
        fork = paper.copy()
        fork[0] = [1, dt, 0, 0]
        assert abs((F - fork)[0, 0]) > 1e-4
    # predict propagates P with that F: P' = F P F^T + Q
    p = params.Observer()
    s = ob.init(p)
    s = ob.ObserverState(x=s.x.at[:, 0].set(jnp.array([1.0, -2.0], jnp.float32)), P=s.P, hold=s.hold)
    s2 = predict_j(s, p)
    for a in range(2):
        F = np.asarray(jac(s.x[a]), np.float64)
        q33 = 0.0 if float(s2.hold[a]) else p.q_w
        expect = F @ np.asarray(s.P[a]) @ F.T + np.diag([p.q_d, p.q_dd, p.q_c, q33])
        np.testing.assert_allclose(np.asarray(s2.P[a]), expect, rtol=1e-6)


def test_outputs_and_no_recompile_on_new_values():
    x = jnp.asarray([[1.0, 2.0, 0.5, 4.0], [-3.0, 0.0, 0.0, 3.0]], jnp.float32)
    s = ob.ObserverState(x=x, P=jnp.zeros((2, 4, 4)), hold=jnp.zeros(2))
    np.testing.assert_allclose(ob.force_estimate(s, 0.1), [1.0 + 0.2 + 0.5, -3.0], rtol=1e-6)
    np.testing.assert_allclose(ob.amplitude(s), [np.sqrt(1 + 0.25), 3.0], rtol=1e-6)
    np.testing.assert_allclose(ob.freq_hz(s), [4 / (2 * np.pi), 3 / (2 * np.pi)], rtol=1e-6)
    step = jax.jit(ob.step)
    p = params.Observer()
    s0 = ob.init(p)
    step(s0, jnp.zeros(2), p)
    step(s0, jnp.ones(2), params.replace(p, q_w=1e-3, freq_online=0.0, r_meas=3.0))
    assert step._cache_size() == 1
