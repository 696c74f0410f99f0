"""Tests of swingjax.analysis.metrics against scipy/numpy and synthetic traces with known answers.

Accuracy bounds below are the measured errors of the paper's estimator plus a margin, with
the reason for each bound; see the `decay_fit` docstring for the limits themselves.
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

from swingjax.analysis import metrics

DT = 0.01                      # 100 Hz, as the rollout's metric traces
WIN = 3000                     # 30 s analysis window
PRE = 400                      # samples before the window in the synthetic traces
TAUS = (1.0, 2.5, 6.4)
FREQS = (0.47, 0.64, 0.94)
PHASES = (0.0, 1.6, 3.1, 4.7)


# ------------------------------------------------------------------------------------------
# synthetic decays: batch built once, analysed with one compile per configuration
# ------------------------------------------------------------------------------------------

def _decay_batch(noise_rel, seed):
    """x = D + A e^(-t/tau) sin(2 pi f t + phi) + noise inside the window, which starts at a
    per-case (traced) sample; before it a different, larger oscillation that must not leak
    into the result. A varies over cases (the method must be scale free), D = 0.3 A."""
    rng = np.random.default_rng(seed)
    xs, starts, cases = [], [], []
    n = PRE + WIN
    for i, (tau, f, ph) in enumerate((a, b, c) for a in TAUS for b in FREQS for c in PHASES):
        amp = 0.05 * (1 + i % 7)                      # 0.05 .. 0.35 m
        s = PRE - 150 * (i % 3)                       # 400, 250, 100
        t = (np.arange(n) - s) * DT
        after = t >= 0
        x = np.where(after, np.exp(-np.clip(t, 0, None) / tau)
                     * np.sin(2 * np.pi * f * t + ph), 1.7 * np.sin(2 * np.pi * 0.3 * t))
        x = amp * (x + 0.3) + noise_rel * amp * rng.standard_normal(n)
        xs.append(x)
        starts.append(s)
        cases.append((tau, f))
    c = np.array(cases)
    return (jnp.asarray(np.stack(xs), jnp.float32), jnp.asarray(starts, jnp.int32),
            c[:, 0], c[:, 1])


@pytest.fixture(scope="module")
def fit_batch():
    # One jit(vmap(...)) per static configuration, shared by the tests of this module.
    def make(c_iters):
        return jax.jit(jax.vmap(lambda x, s: metrics.decay_fit(x, DT, s, WIN, c_iters=c_iters)))
    return {0: make(0), 3: make(3)}


@pytest.fixture(scope="module")
def peak_batch():
    def one(x, s):
        w = jax.lax.dynamic_slice_in_dim(x, s, WIN)
        return metrics.fft_peak_hz(w, DT, pad_to=8192)
    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def batches():
    return {noise: _decay_batch(noise, seed) for noise, seed in ((0.005, 1), (0.02, 2))}


# Max |relative tau error| over these 36 cases, worst of 20 noise seeds (c_iters=3):
#   noise 0.5 %: tau=1: 9.9 % (w tau < 6: the Hilbert envelope of a heavily damped swing
#                is not exponential); tau=2.5: 3.0 %; tau=6.4: 1.5 %.
#   noise 2 %:   tau=1: 15 %; tau=2.5: 7.2 % (noise adds to the envelope in quadrature
#                while C is subtracted linearly: ~-4 % bias); tau=6.4: 3.7 %.
TAU_TOL = {0.005: {1.0: 0.12, 2.5: 0.04, 6.4: 0.03},
           0.02: {1.0: 0.20, 2.5: 0.09, 6.4: 0.05}}


@pytest.mark.parametrize("noise", [0.005, 0.02])
def test_decay_fit_recovers_tau(fit_batch, batches, noise):
    x, s, tau, f = batches[noise]
    r = jax.tree.map(np.asarray, fit_batch[3](x, s))
    err = r["tau_s"] / tau - 1.0
    for t0, tol in TAU_TOL[noise].items():
        e = err[tau == t0]
        assert np.all(np.abs(e) <= tol), (noise, t0, np.round(e, 4))
    # Light damping (w tau >= 7) fits a clean exponential; the fit spans ~2.3 tau.
    light = tau >= 2.5
    assert np.all(r["r2"][light] > 0.9), r["r2"][light]
    assert np.all(r["n_fit"][light] >= 0.2 * tau[light] / DT)
    # A (fitted at the window start) is the swing amplitude, 0.05 .. 0.35, to ~10 %.
    amp = 0.05 * (1 + np.arange(len(tau)) % 7)
    assert np.all(np.abs(r["amplitude0"][light] / amp[light] - 1) < 0.1)
    assert np.all(r["end_to_start"] < 0.5)


def test_decay_fit_paper_estimator_bias(fit_batch, batches):
    # The paper's estimator (c_iters=0) reads the tail median of a not-yet-settled envelope
    # as the residual: tau = 6.4 s in a 30 s window comes out 4.5-6 % short (20 seeds).
    # Where the window is >= 12 tau the residual is only noise and both estimators agree.
    x, s, tau, _ = batches[0.005]
    paper = np.asarray(fit_batch[0](x, s)["tau_s"])
    refined = np.asarray(fit_batch[3](x, s)["tau_s"])
    e = paper[tau == 6.4] / 6.4 - 1
    assert np.all((e > -0.08) & (e < -0.02)), np.round(e, 4)
    short = tau <= 2.5
    np.testing.assert_allclose(paper[short], refined[short], rtol=5e-3)


def test_fft_peak_recovers_frequency(peak_batch, batches):
    # Max |error|, worst of 20 seeds: tau >= 2.5 s: 0.0096 Hz (2 % noise), 0.006 Hz (0.5 %);
    # tau = 1 s: 0.07 Hz -- a heavily damped swing's spectral peak is wide (half width
    # 1/(2 pi tau) = 0.16 Hz) and pulled by its negative-frequency image, so it is not at f.
    for noise in (0.005, 0.02):
        x, s, tau, f = batches[noise]
        err = np.abs(np.asarray(peak_batch(x, s)) - f)
        assert np.all(err[tau >= 2.5] <= 0.01), (noise, np.round(err, 4))
        assert np.all(err[tau == 1.0] <= 0.08), (noise, np.round(err, 4))


def test_fft_peak_interpolation_beats_bin_width():
    # A steady sine between two bins: the bin width is 0.05 Hz (20 s, no padding); the
    # log-parabola refinement must land well inside it, with and without Hann.
    t = np.arange(2000) * DT
    for f in (0.4737, 0.6123, 0.9361):
        x = jnp.asarray(np.sin(2 * np.pi * f * t) + 0.5, jnp.float32)
        assert abs(float(metrics.fft_peak_hz(x, DT)) - f) < 0.01
        assert abs(float(metrics.fft_peak_hz(x, DT, hann=True)) - f) < 0.003
    # Nothing in band, or an all-zero signal -> NaN.
    assert np.isnan(float(metrics.fft_peak_hz(jnp.zeros(2000), DT)))
    assert np.isnan(float(metrics.fft_peak_hz(jnp.ones(64), DT, fmin_hz=0.2, fmax_hz=1.0)))


# ------------------------------------------------------------------------------------------
# Hilbert envelope
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [256, 255, 1000])
def test_hilbert_envelope_matches_scipy(n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal((3, n)) * 2.0 + 0.7
    ref = np.abs(scipy.signal.hilbert(x, axis=-1))
    got = np.asarray(metrics.hilbert_envelope(jnp.asarray(x, jnp.float32)))
    assert got.dtype == np.float32 and got.shape == x.shape
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4 * np.abs(ref).max())
    # Zero padding as scipy's N, cut back to the input samples.
    refp = np.abs(scipy.signal.hilbert(x, N=2 * n + 3, axis=-1))[..., :n]
    gotp = np.asarray(metrics.hilbert_envelope(jnp.asarray(x, jnp.float32), n_fft=2 * n + 3))
    np.testing.assert_allclose(gotp, refp, rtol=1e-4, atol=1e-4 * np.abs(refp).max())


# ------------------------------------------------------------------------------------------
# decay_fit: no decay, too few samples, masks
# ------------------------------------------------------------------------------------------

def test_decay_fit_flags_growth_steady_and_noise():
    rng = np.random.default_rng(5)
    t = np.arange(WIN) * DT
    sig = [np.exp(t / 8) * np.sin(2 * np.pi * 0.6 * t),                    # growing, clean
           0.05 * np.exp(t / 8) * np.sin(2 * np.pi * 0.6 * t)
           + 0.02 * rng.standard_normal(WIN),                              # growing, noisy
           np.sin(2 * np.pi * 0.6 * t + 0.3),                              # steady (limit cycle)
           np.sin(2 * np.pi * 0.6 * t) + 0.02 * rng.standard_normal(WIN)]  # steady, noisy
    noise = [rng.standard_normal(WIN) for _ in range(6)]                   # no swing at all
    x = jnp.asarray(np.stack(sig + noise), jnp.float32)
    r = jax.tree.map(np.asarray, jax.vmap(lambda v: metrics.decay_fit(v, DT, 0, WIN))(x))
    # No decay -> +inf, never a finite (let alone negative) time constant.
    assert np.all(np.isposinf(r["tau_s"])), r["tau_s"]
    assert np.all(r["end_to_start"][:2] > 2.0) and r["grew"][:2].all()    # growing
    assert np.all(np.abs(r["end_to_start"][2:] - 1) < 0.1)      # steady and noise
    # Noise: also no regression to speak of (a handful of samples, R^2 NaN or low).
    r2 = r["r2"][4:]
    assert np.all(np.isnan(r2) | (r2 < 0.3)), r2


def test_decay_fit_refuses_a_sustained_oscillation_around_a_transient():
    # A +-1 m swing whose envelope wanders (the 2 s means of a diverged fork rollout of
    # gain_damping, 0.5-1.2 m) or that settles from 2 m onto a 1 m limit cycle: its residual C
    # is of the order of where it started, and a fit of the few samples above C returned 0.8 s
    # at the old threshold (0.9).
    rng = np.random.default_rng(11)
    t = np.arange(2000) * DT
    wander = np.repeat([1.22, 0.99, 1.02, 1.12, 0.62, 0.96, 0.53, 0.76, 0.67, 0.90], 200)
    wander = np.convolve(np.pad(wander, 50, mode="edge"), np.ones(50) / 50, mode="same")[50:-50]
    settle = 1.0 + np.exp(-t / 2.0)
    sig = [wander * np.sin(2 * np.pi * 0.5 * t),
           settle * np.sin(2 * np.pi * 0.5 * t),
           settle * np.sin(2 * np.pi * 0.5 * t) + 0.02 * rng.standard_normal(2000)]
    x = jnp.asarray(np.stack(sig), jnp.float32)
    r = jax.tree.map(np.asarray, jax.vmap(lambda v: metrics.decay_fit(v, DT, 0, 2000))(x))
    assert np.all(np.isposinf(r["tau_s"])), r["tau_s"]
    assert np.all((r["end_to_start"] > metrics.STEADY_RATIO) & (r["end_to_start"] < 0.9)), r["end_to_start"]
    # the residual is the sustained swing, not a remainder of the decay
    np.testing.assert_allclose(r["residual_c"][1:], 1.0, rtol=0.1)


def test_decay_fit_keeps_every_decay_that_halves_in_the_window():
    # Genuine decays, tau 1-15 s in the paper's 20 s window, clean and noisy: the no-decay rule
    # leaves them exactly as the estimator has them (the same tau as with no rule at all).
    rng = np.random.default_rng(12)
    t = np.arange(2000) * DT
    taus = np.array([1.0, 2.5, 4.0, 6.4, 10.0, 15.0] * 2)
    noise = np.repeat([0.0, 0.02], 6)
    x = np.exp(-t / taus[:, None]) * np.sin(2 * np.pi * 0.5 * t + 0.7) + 0.2
    x = jnp.asarray(x + noise[:, None] * rng.standard_normal(x.shape), jnp.float32)
    fit = lambda ratio: jax.tree.map(np.asarray, jax.vmap(lambda v: metrics.decay_fit(v, DT, 0, 2000,
                                                                              steady_ratio=ratio))(x))
    r, unruled = fit(metrics.STEADY_RATIO), fit(np.inf)
    assert np.all(np.isfinite(r["tau_s"])), r["tau_s"]
    np.testing.assert_array_equal(r["tau_s"], unruled["tau_s"])
    assert np.all(r["end_to_start"] < metrics.STEADY_RATIO), r["end_to_start"]
    assert not r["grew"].any()


def test_decay_fit_does_not_invent_a_decay_of_a_swing_that_grew():
    # Pumped up mid-window (x1.6 to x2.4 of its start), then cut back below a third of its start:
    # the envelope ends low, so end_to_start alone passes it, and the fit over the fall read
    # 1-2 s. A decay time of a swing that got larger is invented: +inf, flagged as grown.
    # A swing that grows by less than the margin and then decays keeps its tau.
    t = np.arange(2000) * DT
    bump = lambda height: 1.0 + (height - 1.0) * np.exp(-((t - 6.0) / 1.5) ** 2)
    fall = np.where(t < 6.0, 1.0, np.exp(-(t - 6.0) / 1.5))
    sig = [bump(h) * fall * np.sin(2 * np.pi * 0.5 * t) for h in (1.6, 2.0, 2.4, 1.1)]
    x = jnp.asarray(np.stack(sig), jnp.float32)
    r = jax.tree.map(np.asarray, jax.vmap(lambda v: metrics.decay_fit(v, DT, 0, 2000))(x))
    unruled = jax.tree.map(np.asarray, jax.vmap(
        lambda v: metrics.decay_fit(v, DT, 0, 2000, growth_ratio=np.inf))(x))
    assert np.all(np.isfinite(unruled["tau_s"][:3])) and np.all(unruled["end_to_start"] < metrics.STEADY_RATIO)
    assert np.all(np.isposinf(r["tau_s"][:3])) and r["grew"][:3].all(), (r["tau_s"], r["grew"])
    assert not r["grew"][3] and np.isfinite(r["tau_s"][3])


def test_decay_fit_too_few_samples_is_nan():
    t = np.arange(WIN) * DT
    x = jnp.asarray(np.exp(-t / 2.5) * np.sin(2 * np.pi * 0.6 * t), jnp.float32)
    r = metrics.decay_fit(x, DT, 0, WIN, min_samples=WIN)
    assert np.isnan(float(r["tau_s"])) and np.isnan(float(r["r2"]))
    assert np.isnan(float(r["amplitude0"]))


def test_decay_fit_valid_mask():
    rng = np.random.default_rng(9)
    t = np.arange(WIN) * DT
    clean = np.exp(-t / 2.5) * np.sin(2 * np.pi * 0.64 * t + 1.0) + 0.3 \
        + 0.005 * rng.standard_normal(WIN)
    ref = metrics.decay_fit(jnp.asarray(clean, jnp.float32), DT, 0, WIN)
    # All-valid mask == no mask.
    same = metrics.decay_fit(jnp.asarray(clean, jnp.float32), DT, 0, WIN,
                       valid=jnp.ones(WIN, bool))
    for k in ref:
        np.testing.assert_allclose(np.asarray(same[k]), np.asarray(ref[k]), rtol=1e-6)
    # Garbage (NaN, huge) in the settled part, marked invalid: the result barely moves.
    bad = clean.copy()
    bad[2500:2530] = np.nan
    bad[2700:2710] = 1e3
    valid = np.isfinite(bad) & (np.abs(bad) < 10)
    r = metrics.decay_fit(jnp.asarray(bad, jnp.float32), DT, 0, WIN, valid=jnp.asarray(valid))
    assert np.isfinite(float(r["tau_s"]))
    assert abs(float(r["tau_s"]) / float(ref["tau_s"]) - 1) < 0.01


# ------------------------------------------------------------------------------------------
# convergence time
# ------------------------------------------------------------------------------------------

REF = 0.5


def _trace(inside_runs, n=1500):
    """est = REF inside the given [a, b) sample runs, 20 % off elsewhere."""
    est = np.full(n, REF * 1.2, np.float32)
    for a, b in inside_runs:
        est[a:b] = REF * (1 + 0.04 * np.sin(np.arange(b - a)))   # inside +-5 %
    return est


CONV_CASES = [
    # (inside runs, hold, expected default, expected until_end)
    ([(300, 1500)], 200, 3.00, 3.00),                      # converges at 3 s and stays
    ([(100, 250), (400, 1500)], 200, 4.00, 4.00),          # 150 < hold, then re-enters
    ([(100, 250), (400, 1500)], 100, 1.00, 4.00),          # 150 >= hold
    ([(100, 350), (500, 1500)], 200, 1.00, 5.00),          # in 2.5 s, out, back in
    ([(100, 350), (500, 1400)], 200, 1.00, np.nan),        # leaves before the end
    ([(1350, 1500)], 200, np.nan, np.nan),                 # only 150 samples at the end
    ([], 200, np.nan, np.nan),                             # never
    ([(0, 200)], 200, 0.00, np.nan),                       # exactly hold from the start
]


@pytest.fixture(scope="module")
def conv_fns():
    return {(h, u): jax.jit(jax.vmap(partial(metrics.convergence_time, hold=h, until_end=u),
                                     in_axes=(0, None, None)))
            for h in (100, 200) for u in (False, True)}


def test_convergence_time_known_answers(conv_fns):
    for until_end in (False, True):
        for hold in (100, 200):
            cases = [c for c in CONV_CASES if c[1] == hold]
            est = jnp.asarray(np.stack([_trace(c[0]) for c in cases]))
            got = np.asarray(conv_fns[(hold, until_end)](est, REF, DT))
            want = np.array([c[3] if until_end else c[2] for c in cases])
            np.testing.assert_allclose(got, want, atol=1e-5, equal_nan=True,
                                       err_msg=f"hold={hold} until_end={until_end}")


def test_convergence_time_edges():
    est = _trace([(300, 1500)])
    # NaN estimates are outside the band.
    e2 = est.copy()
    e2[400] = np.nan
    assert abs(float(metrics.convergence_time(e2, REF, DT)) - 4.01) < 1e-5
    # A per-sample reference, the tolerance and dt are traced values.
    assert abs(float(metrics.convergence_time(est, jnp.full(1500, REF), 0.02)) - 6.0) < 1e-5
    assert float(metrics.convergence_time(est, REF, DT, tol=0.25)) == 0.0
    # Trace shorter than hold -> NaN.
    assert np.isnan(float(metrics.convergence_time(est[:150], REF, DT)))


def test_final_freq_error():
    est = np.concatenate([np.full(500, 0.6), np.full(200, 0.49)]).astype(np.float32)
    r = metrics.final_freq_error(est, 0.5, 200)
    assert abs(float(r["mean_hz"]) - 0.49) < 1e-6
    assert abs(float(r["err_hz"]) + 0.01) < 1e-6
    assert abs(float(r["err_pct"]) + 2.0) < 1e-4


# ------------------------------------------------------------------------------------------
# swing size, relative displacement
# ------------------------------------------------------------------------------------------

def test_rms_max_against_numpy():
    rng = np.random.default_rng(3)
    x = np.abs(rng.standard_normal((5, 1000))).astype(np.float32)
    starts = np.array([0, 17, 400, 800, 999 - 200])
    f = jax.jit(jax.vmap(partial(metrics.rms_max, length=200)))
    r = f(jnp.asarray(x), jnp.asarray(starts))
    for i, s in enumerate(starts):
        w = x[i, s:s + 200].astype(np.float64)
        np.testing.assert_allclose(float(r["rms"][i]), np.sqrt(np.mean(w * w)), rtol=1e-5)
        assert float(r["max"][i]) == w.max()
    # A start past the end is clamped (dynamic_slice): the last `length` samples.
    rr = metrics.rms_max(x[0], 950, 200)
    assert float(rr["max"]) == x[0, -200:].max()


def test_relative_displacement():
    rng = np.random.default_rng(4)
    v = rng.standard_normal((7, 3)).astype(np.float32)
    p = rng.standard_normal((7, 3)).astype(np.float32)
    r = metrics.relative_displacement(v, p)
    np.testing.assert_allclose(np.asarray(r["dx_m"]), v[:, 0] - p[:, 0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(r["dy_m"]), v[:, 1] - p[:, 1], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(r["norm_m"]),
                               np.hypot(v[:, 0] - p[:, 0], v[:, 1] - p[:, 1]), rtol=1e-5)


# ------------------------------------------------------------------------------------------
# batched == unbatched, float32 out
# ------------------------------------------------------------------------------------------

def test_vmap_matches_unbatched(fit_batch, peak_batch, batches):
    x, s, _, _ = batches[0.02]
    rb = fit_batch[0](x, s)
    pb = peak_batch(x, s)
    for i in (0, 13, 35):
        r1 = metrics.decay_fit(x[i], DT, s[i], WIN)
        for k in r1:
            assert rb[k].dtype == r1[k].dtype
            np.testing.assert_allclose(np.asarray(rb[k][i]), np.asarray(r1[k]), rtol=1e-4)
        w = x[i, int(s[i]):int(s[i]) + WIN]
        np.testing.assert_allclose(float(pb[i]), float(metrics.fft_peak_hz(w, DT, pad_to=8192)),
                                   rtol=1e-5)
    assert rb["tau_s"].dtype == jnp.float32 and pb.dtype == jnp.float32
    est = jnp.asarray(np.stack([_trace(c[0]) for c in CONV_CASES]))
    cb = jax.vmap(metrics.convergence_time, in_axes=(0, None, None))(est, REF, DT)
    for i in range(len(CONV_CASES)):
        np.testing.assert_array_equal(np.asarray(cb[i]),
                                      np.asarray(metrics.convergence_time(est[i], REF, DT)))


def test_new_values_do_not_recompile():
    # Window position, dt, thresholds are traced: new values reuse the compiled function.
    rng = np.random.default_rng(11)
    x = jnp.asarray(rng.standard_normal(1200), jnp.float32)
    metrics.decay_fit(x, DT, 0, 1000)
    n0 = metrics.decay_fit._cache_size()
    for s, dt, fr in ((10, 0.01, 0.1), (150, 0.02, 0.2), (200, 0.005, 0.05)):
        metrics.decay_fit(x, dt, s, 1000, floor_rel=fr, steady_ratio=0.8)
    # +1: passing defaulted keywords is a new call signature for jit, new values are not.
    assert metrics.decay_fit._cache_size() == n0 + 1
    metrics.convergence_time(x, 0.5, DT, tol=0.05)
    n1 = metrics.convergence_time._cache_size()
    metrics.convergence_time(x + 1, 0.7, 0.02, tol=0.1)
    assert metrics.convergence_time._cache_size() == n1


def test_valid_mask_under_vmap():
    x, s, _, _ = _decay_batch(0.005, 7)
    valid = jnp.ones(x.shape, bool).at[:, -100:].set(False)
    rb = jax.vmap(lambda a, b, v: metrics.decay_fit(a, DT, b, WIN, valid=v))(x[:4], s[:4], valid[:4])
    for i in range(4):
        r1 = metrics.decay_fit(x[i], DT, s[i], WIN, valid=valid[i])
        np.testing.assert_allclose(np.asarray(rb["tau_s"][i]), np.asarray(r1["tau_s"]),
                                   rtol=1e-4)
