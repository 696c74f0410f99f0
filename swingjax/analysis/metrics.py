"""Evaluation metrics of the paper (section III, "Evaluation Metrics"), computed on device.

Every function is pure JAX, float32, already jitted with its structural arguments static (listed
in each docstring): shapes and window *lengths* are static ints, window *positions* and physical
values may be traced, so they work as they are inside a jitted, vmapped sweep. Where the paper
is explicit the estimators follow it, where it is silent the choice is documented in the
function; the decay estimator's limits are in `decay_fit` (measured in tests/test_metrics.py).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from swingjax.sim.params import GRAVITY_M_S2

__all__ = [
    "hilbert_envelope",
    "decay_fit",
    "fft_peak_hz",
    "convergence_time",
    "final_freq_error",
    "rms_max",
    "relative_displacement",
    "pivot_energy",
]

_F32 = jnp.float32
# Fraction of the window whose envelope median is the paper's residual offset C.
TAIL_FRACTION = 0.2
# decay_fit's "no decay": the residual C is at least this share of the starting envelope. The
# paper's C is a small remainder; a C of the order of the swing means the envelope did not fall
# (steady, growing, noise) or settled into a sustained oscillation, around which a fit of a few
# samples would report a short, meaningless tau (0.82 s for a diverged +-1 m rollout at 0.9).
STEADY_RATIO = 0.5
# An envelope that rises above its starting level by this factor inside the window has grown:
# whatever it does afterwards, a decay time of it would be invented (issue 26, item 3).
GROWTH_RATIO = 1.25


def _tail_count(length: int) -> int:
    # Static number of samples in the final 20 % (at least one).
    return max(1, int(round(TAIL_FRACTION * length)))


def _next_pow2(n: int) -> int:
    return 1 << max(0, int(n - 1).bit_length())


# ----------------------------------------------------------------------------------------------
# Hilbert envelope
# ----------------------------------------------------------------------------------------------

def _analytic_gain(n: int) -> np.ndarray:
    # scipy.signal.hilbert's frequency-domain gain: keep DC (and Nyquist for even n),
    # double the positive frequencies, zero the negative ones.
    h = np.zeros(n, dtype=np.float32)
    if n % 2 == 0:
        h[0] = h[n // 2] = 1.0
        h[1:n // 2] = 2.0
    else:
        h[0] = 1.0
        h[1:(n + 1) // 2] = 2.0
    return h


@partial(jax.jit, static_argnames=("n_fft",))
def hilbert_envelope(x, n_fft: int | None = None):
    """|analytic signal| of `x` along its last axis, as `abs(scipy.signal.hilbert(x, N=n_fft))`.

    Nothing is removed from `x` (no mean, no detrend, no window): the caller decides.
    `n_fft` (static, >= x.shape[-1]) zero-pads before the FFT, as scipy's `N`; the result is
    then cut back to the input's length, i.e. the envelope at the input samples.
    """
    x = jnp.asarray(x, _F32)
    n = x.shape[-1]
    nf = n if n_fft is None else int(n_fft)
    if nf < n:
        raise ValueError(f"hilbert_envelope: n_fft={nf} is shorter than the signal ({n})")
    spec = jnp.fft.fft(x, n=nf, axis=-1)
    analytic = jnp.fft.ifft(spec * jnp.asarray(_analytic_gain(nf)), axis=-1)
    return jnp.abs(analytic)[..., :n].astype(_F32)


# ----------------------------------------------------------------------------------------------
# Decay time constant (the paper's tau)
# ----------------------------------------------------------------------------------------------

def _median(v, mask):
    # Median that works under vmap: plain sort-based jnp.median when every sample counts,
    # nanmedian over the masked-out-as-NaN samples otherwise (NaN if none is valid).
    if mask is None:
        return jnp.median(v)
    return jnp.nanmedian(jnp.where(mask, v, jnp.nan))


def _log_linear_fit(t, y_pos, mask, min_samples):
    """Least squares of ln(y) on t over `mask` (weights 0/1, no boolean indexing).

    Returns slope, intercept, r2, n. Centred sums keep float32 accurate for t up to minutes.
    """
    w = mask.astype(_F32)
    n = jnp.sum(w)
    ly = jnp.log(jnp.where(mask, y_pos, 1.0))     # 1.0 -> log 0, never used (w = 0)
    n_safe = jnp.maximum(n, 1.0)
    tm = jnp.sum(w * t) / n_safe
    ym = jnp.sum(w * ly) / n_safe
    dtc = (t - tm) * w
    dyc = (ly - ym) * w
    sxx = jnp.sum(dtc * dtc)
    sxy = jnp.sum(dtc * dyc)
    syy = jnp.sum(dyc * dyc)
    ok = (n >= min_samples) & (sxx > 0)
    slope = jnp.where(ok, sxy / jnp.where(sxx > 0, sxx, 1.0), jnp.nan)
    intercept = ym - slope * tm
    # R^2 = 1 - SS_res/SS_tot = Sxy^2 / (Sxx Syy). A perfectly flat ln(env) has no variance
    # to explain: report 0 (no evidence of a decay).
    r2 = jnp.where(syy > 0, sxy * sxy / jnp.where(ok, sxx, 1.0) / jnp.where(syy > 0, syy, 1.0),
                   0.0)
    r2 = jnp.where(ok, r2, jnp.nan)
    return slope, intercept, r2, n


@partial(jax.jit, static_argnames=("length", "offset", "edge_samples", "min_samples",
                                   "c_iters"))
def decay_fit(x, dt, start, length: int, valid=None, *, floor_rel=0.1, steady_ratio=STEADY_RATIO,
              growth_ratio=GROWTH_RATIO, offset: str = "tail", edge_samples: int = 20,
              min_samples: int = 20, c_iters: int = 0, growth_smooth: int = 50):
    """Decay time constant of the swing in x[start:start+length] by the paper's method.

    Static: `length`, `offset`, `edge_samples`, `min_samples`, `c_iters`, `growth_smooth`. Traced: `x`, `dt`,
    `start`, `valid`, `floor_rel`, `steady_ratio`, `growth_ratio`. `start` is clamped to
    [0, len(x) - length] (dynamic_slice semantics). `valid` (optional, bool, shape of x)
    marks usable samples: the others are left out of every median and of the regression,
    and set to zero before the Hilbert transform.

    Steps (paper, section III "Evaluation Metrics"), with the choices the paper leaves open:
      1. Offset removal. d_rel carries a DC offset under drag or attitude bias. Left in, an
         offset D makes the envelope sqrt(A^2 + D^2 + 2 A D cos(wt)): a ripple at the swing
         frequency and a floor near |D| that the log fit cannot separate once A < D. So the
         rest position is subtracted first. Default `offset="tail"`: the median of the
         signal over the same final 20 % the paper uses for C, i.e. where the swing has
         settled. `"mean"` (window mean) is biased by the oscillation's own mean,
         O(A / (w T)), and was slightly less accurate on synthetic decays; `"none"` keeps
         the raw signal.
      2. Envelope = |hilbert| of the window zero-padded to the next power of two >= 2 length.
         The FFT treats the window as periodic; unpadded, the jump from the last (settled)
         to the first (large) sample puts a Gibbs artefact into the final 20 % -- exactly
         where C is measured -- which biased tau by tens of % on synthetic decays.
      3. Residual C = median of the final 20 % of the envelope; env_clean = env - C.
      4. Least squares of ln(env_clean) on t (t = 0 at the window start) over one
         contiguous stretch of samples with env_clean > floor_rel * max(env_clean) (relative,
         so scale free; 0.1 makes the fit span ~2.3 tau), skipping the first `edge_samples`
         (the Hilbert edge artefact of a window that starts mid-swing) and ending where
         env_clean first comes down to 0 (the decay has reached the residual). Without a
         floor the noise-level tail, where ln(env_clean) -> -inf, dominates the fit; without
         the end, isolated noise peaks late in the window pass the floor and, with their
         leverage in t, multiplied tau by 5-10 on some synthetic decays.
      tau = -1/slope. No decay gives tau = +inf: slope >= 0, or a residual C of at least
      `steady_ratio` (default STEADY_RATIO, 0.5) of the starting envelope (`end_to_start`).
      That one model-free ratio covers an envelope that does not fall (steady, growing,
      noise: ratio ~1 or more) and one that settles at a sustained oscillation of the order
      of its start (a limit cycle, a diverged rollout), where a fit over the few samples
      above the residual would otherwise return a short, meaningless tau. It also marks a
      decay too slow for the window (a clean exponential keeps half its start from the
      head to the tail median for tau > ~1.1 T), which the paper's estimator cannot
      measure anyway (below). A swing whose envelope (averaged over `growth_smooth` samples) rises after the
      first 20 % above `growth_ratio` (1.25) times its largest value in them has grown: tau = +inf and `grew` is set, however
      low it ends. Fewer than `min_samples` samples
      in the fit (of a swing that did decay) gives NaN for tau_s, r2 and amplitude0.
    `c_iters` > 0 (not in the paper) re-estimates C a few times as the median of
    env - A exp(-t/tau) over the final 20 % and refits, which removes most of the paper
    estimator's bias for long tau (below). Default 0 = the paper's estimator, so simulated
    tau compare with the paper's.

    Known limits, measured on synthetic decays A e^(-t/tau) sin(2 pi f t + phi) + offset +
    white noise (tests/test_metrics.py):
      - The final-20 % envelope still holds part of the decay when the window is shorter
        than ~6 tau, so C is too large and tau too short: tau = 6.4 s reads -5 % in 30 s,
        -18 % in 20 s; slow decays saturate (true 10 / 20 / 40 s read 6.4 / 7.1 / 7.7 s in a
        20 s window). `c_iters=3` gives <= 1.5 % in 30 s (3.7 % at 2 % noise) and <= 5 %
        in 20 s (8.5 % at 2 % noise) for tau = 6.4 s; it cannot help once tau >~ T/2.
      - Heavily damped swings (w tau < ~6, e.g. tau = 1 s at 0.47 Hz) have a Hilbert
        envelope that is not exponential (relative ripple ~ 1/(2 w tau), phase dependent),
        so tau is good to only ~10 % there whatever the fit.
      - Broadband noise of std s lowers env - C near the floor by ~1.2 s (noise adds to the
        envelope in quadrature, C subtracts linearly): at s = 2 % of A tau reads ~4 % low.
    Returns a dict of float32 scalars (n_fit int32): tau_s, residual_c (C, units of x),
    r2 (of the log-linear fit), amplitude0 (fitted A at the window start, units of x),
    n_fit (samples in the regression), end_to_start (the paper's C over the median
    envelope of the first 20 % after the edge: ~0 decayed, ~1 steady, > 1 growing), grew
    (bool: the envelope rose above growth_ratio times its start inside the window).
    residual_c is the refined C when c_iters > 0.
    """
    x = jnp.asarray(x, _F32)
    dt = jnp.asarray(dt, _F32)
    if length > x.shape[-1]:
        raise ValueError(f"decay_fit: window length {length} exceeds the trace ({x.shape[-1]})")
    w = jax.lax.dynamic_slice_in_dim(x, start, length, axis=-1)
    v = None if valid is None else jax.lax.dynamic_slice_in_dim(
        jnp.asarray(valid, bool), start, length, axis=-1)
    nt = _tail_count(length)
    v_tail = None if v is None else v[-nt:]

    if offset == "tail":
        off = _median(w[-nt:], v_tail)
    elif offset == "mean":
        off = (jnp.mean(w) if v is None
               else jnp.sum(jnp.where(v, w, 0.0)) / jnp.maximum(jnp.sum(v), 1))
    elif offset == "none":
        off = jnp.zeros((), _F32)
    else:
        raise ValueError(f"decay_fit: offset must be 'tail', 'mean' or 'none', got {offset!r}")
    w0 = w - off
    if v is not None:
        w0 = jnp.where(v, w0, 0.0)

    env = hilbert_envelope(w0, n_fft=_next_pow2(2 * length))
    t = jnp.arange(length, dtype=_F32) * dt
    usable = jnp.arange(length) >= edge_samples
    if v is not None:
        usable = usable & v

    def fit(c):
        ec = env - c
        peak = jnp.max(jnp.where(usable, ec, -jnp.inf))
        # Relative floor, never below a tiny absolute one so ln() stays finite.
        floor = jnp.maximum(floor_rel * peak, 1e-12)
        # One contiguous stretch: from the first usable sample above the floor to where the
        # envelope first comes back down to the residual (env_clean <= 0). Later noise peaks
        # that poke above the floor are not the decay, and being far out in t they would
        # have the largest leverage on the slope.
        started = jnp.cumsum(usable & (ec > floor)) > 0
        reached = jnp.cumsum(usable & started & (ec <= 0)) > 0
        mask = usable & (ec > floor) & ~reached
        return _log_linear_fit(t, ec, mask, min_samples)

    c0 = _median(env[-nt:], v_tail)          # the paper's residual C
    c = c0
    slope, intercept, r2, n = fit(c)
    for _ in range(c_iters):
        model_tail = jnp.exp(intercept + slope * t[-nt:])
        c_new = _median(env[-nt:] - model_tail, v_tail)
        # Keep the previous C where the fit failed (NaN) or grows (no decay to remove).
        c = jnp.where(jnp.isfinite(c_new) & (slope < 0), c_new, c)
        slope, intercept, r2, n = fit(c)

    # Model-free check: envelope level at the end (the paper's C, before any refinement)
    # over the level at the start (median of the first 20 % after the edge). ~0 for a
    # complete decay, ~1 for a steady swing, > 1 for a growing one. A swing whose envelope
    # ends no lower than it started has no finite decay time, whatever the regression over
    # a few samples (of Hilbert edge artefact, typically) says.
    e0 = min(edge_samples, length - nt)
    head = _median(env[e0:e0 + nt], None if v is None else v[e0:e0 + nt])
    end_to_start = c0 / head

    tau = jnp.where(slope < 0, -1.0 / jnp.where(slope < 0, slope, -1.0), jnp.inf)
    tau = jnp.where(jnp.isnan(slope), jnp.nan, tau)
    tau = jnp.where(end_to_start >= steady_ratio, jnp.inf, tau)
    # Growth: a swing pumped up inside the window and then cut back (a limit cycle, a flip
    # caught late) can end below half its start, and the fit over its fall reads a short tau
    # that the swing never had. The envelope's largest value after the head, against the head.
    # Both levels are maxima of the envelope averaged over `growth_smooth` samples (a quarter
    # of a 0.5 Hz swing at 100 Hz), so that noise peaks do not count as growth and a fast decay
    # is measured from where it starts.
    k = min(max(growth_smooth, 1), length)
    kernel = jnp.ones(k, _F32) / k
    weight = jnp.convolve(usable.astype(_F32), kernel, mode="same")
    smooth = jnp.convolve(jnp.where(usable, env, 0.0), kernel, mode="same") / jnp.maximum(weight, 1e-6)
    idx = jnp.arange(length)
    head_max = jnp.max(jnp.where(usable & (idx >= e0) & (idx < e0 + nt), smooth, -jnp.inf))
    later_max = jnp.max(jnp.where(usable & (idx >= e0 + nt), smooth, -jnp.inf))
    grew = later_max > growth_ratio * head_max
    tau = jnp.where(grew, jnp.inf, tau)
    return dict(
        tau_s=tau.astype(_F32),
        residual_c=jnp.asarray(c, _F32),
        r2=r2.astype(_F32),
        amplitude0=jnp.exp(intercept).astype(_F32),
        n_fit=n.astype(jnp.int32),
        end_to_start=end_to_start.astype(_F32),
        grew=grew,
    )


# ----------------------------------------------------------------------------------------------
# FFT peak frequency
# ----------------------------------------------------------------------------------------------

@partial(jax.jit, static_argnames=("pad_to", "hann"))
def fft_peak_hz(x, dt, fmin_hz=0.2, fmax_hz=2.0, pad_to: int | None = None,
                hann: bool = False):
    """Frequency [Hz] of the largest |rfft| peak of the 1-D signal `x` within [fmin, fmax].

    Static: `pad_to` (FFT length >= len(x); None = len(x), no padding), `hann`. Traced: the
    rest. The mean is removed first (DC offset of d_rel would otherwise leak into the lowest
    bins); `hann=True` applies a Hann window (less leakage, wider peak; exact on clean
    decays, but it tapers away the start of a window where a fast decay keeps its energy,
    so with 2 % noise a tau = 1 s swing's peak was lost to noise). The paper names neither,
    so the default is the plain FFT. The peak bin is refined by a parabola through
    the log magnitudes of it and its two neighbours (exact for a Gaussian peak), so the
    resolution is far better than 1/T; zero padding (pad_to >= 4 len(x)) makes the parabola
    fit better still. NaN if no bin lies in the band or the signal is all zeros.
    """
    x = jnp.asarray(x, _F32)
    dt = jnp.asarray(dt, _F32)
    n = x.shape[-1]
    nf = n if pad_to is None else int(pad_to)
    if nf < n:
        raise ValueError(f"fft_peak_hz: pad_to={nf} is shorter than the signal ({n})")
    x = x - jnp.mean(x)
    if hann:
        x = x * jnp.asarray(np.hanning(n), _F32)
    mag = jnp.abs(jnp.fft.rfft(x, n=nf))
    nb = mag.shape[-1]
    df = 1.0 / (nf * dt)
    f = jnp.arange(nb, dtype=_F32) * df
    band = (f >= fmin_hz) & (f <= fmax_hz)
    logm = jnp.log(mag + 1e-30)
    k = jnp.argmax(jnp.where(band, logm, -jnp.inf))
    # Neighbours come from the full spectrum (a peak on the band edge is still refined).
    km = jnp.clip(k - 1, 0, nb - 1)
    kp = jnp.clip(k + 1, 0, nb - 1)
    a, b, c = logm[km], logm[k], logm[kp]
    den = a - 2.0 * b + c
    interior = (k > 0) & (k < nb - 1) & (den < 0)
    delta = jnp.where(interior, 0.5 * (a - c) / jnp.where(interior, den, -1.0), 0.0)
    delta = jnp.clip(delta, -0.5, 0.5)
    fpk = (k.astype(_F32) + delta) * df
    ok = jnp.any(band) & (mag[k] > 0)
    return jnp.where(ok, fpk, jnp.nan).astype(_F32)


# ----------------------------------------------------------------------------------------------
# Frequency convergence
# ----------------------------------------------------------------------------------------------

@partial(jax.jit, static_argnames=("hold", "until_end"))
def convergence_time(est_hz, ref_hz, dt, tol=0.05, hold: int = 200, until_end: bool = False):
    """First time [s] from the trace start at which `est_hz` has converged to `ref_hz`.

    Static: `hold`, `until_end`. `ref_hz` is a scalar or broadcasts against `est_hz` (1-D).
    A sample k is "inside" when |est[k] - ref| <= tol * |ref| (NaN estimates are outside).
    Default (the paper's table caption: "stay within +-5 % of the FFT peak for 200
    consecutive samples"): the earliest k such that samples k .. k+hold-1 are all inside.
    `until_end=True`: the earliest k such that every sample from k to the end is inside and
    at least `hold` samples remain -- a stricter "converged and stays" reading, which is
    later (never earlier) than the default when the estimate leaves the band again.
    Returns k * dt, or NaN if no such k exists. The caller adds the trace's start time.
    """
    est = jnp.asarray(est_hz, _F32)
    ref = jnp.asarray(ref_hz, _F32)
    n = est.shape[-1]
    if hold < 1:
        raise ValueError(f"convergence_time: hold must be >= 1, got {hold}")
    if n < hold:
        return jnp.asarray(jnp.nan, _F32)
    inside = jnp.abs(est - ref) <= tol * jnp.abs(ref)
    if until_end:
        # outside_after[k] = number of outside samples in k..n-1 (reverse cumulative sum).
        outside_after = jnp.cumsum((~inside)[::-1].astype(jnp.int32))[::-1]
        ok = (outside_after == 0) & (jnp.arange(n) <= n - hold)
    else:
        # Inside-count of samples k..k+hold-1 from a cumulative sum, k = 0 .. n-hold.
        c = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(inside.astype(jnp.int32))])
        ok = (c[hold:] - c[:-hold]) == hold
    k = jnp.argmax(ok)
    t = k.astype(_F32) * jnp.asarray(dt, _F32)
    return jnp.where(jnp.any(ok), t, jnp.nan).astype(_F32)


@partial(jax.jit, static_argnames=("n_last",))
def final_freq_error(est_hz, ref_hz, n_last: int):
    """Signed error of the mean of the last `n_last` (static) estimates against `ref_hz`.

    Returns dict: mean_hz, err_hz = mean - ref, err_pct = 100 * err_hz / ref. The paper's
    "EKF-FFT difference" is the absolute value of these.
    """
    est = jnp.asarray(est_hz, _F32)
    ref = jnp.asarray(ref_hz, _F32)
    if not 1 <= n_last <= est.shape[-1]:
        raise ValueError(f"final_freq_error: n_last={n_last} not in 1..{est.shape[-1]}")
    m = jnp.mean(est[..., -n_last:], axis=-1)
    err = m - ref
    return dict(mean_hz=m, err_hz=err, err_pct=(100.0 * err / ref).astype(_F32))


# ----------------------------------------------------------------------------------------------
# Swing size and relative displacement
# ----------------------------------------------------------------------------------------------

@partial(jax.jit, static_argnames=("length",))
def rms_max(x_norm, start, length: int):
    """RMS and max of |x| over x[start:start+length] (`length` static, `start` traced and
    clamped to [0, len(x) - length]). Meant for ||d_rel|| (already a norm, so |x| = x).

    Returns dict: rms, max.
    """
    x = jnp.asarray(x_norm, _F32)
    if length > x.shape[-1]:
        raise ValueError(f"rms_max: window length {length} exceeds the trace ({x.shape[-1]})")
    w = jax.lax.dynamic_slice_in_dim(x, start, length, axis=-1)
    return dict(rms=jnp.sqrt(jnp.mean(w * w, axis=-1)), max=jnp.max(jnp.abs(w), axis=-1))


@jax.jit
def relative_displacement(vehicle_pos, payload_pos):
    """Horizontal vehicle-minus-payload displacement, the paper's d_rel.

    `vehicle_pos`, `payload_pos`: (..., 3) positions in a frame whose third axis is vertical
    (MuJoCo world z-up, or NED: both have x, y horizontal). The paper's MoCap frame was Y-up,
    which is why it writes d_rel from the x and z components; here they are x and y.
    Returns dict: dx_m, dy_m (per axis, shape (...)), norm_m = sqrt(dx^2 + dy^2).
    """
    d = (jnp.asarray(vehicle_pos, _F32)[..., :2] - jnp.asarray(payload_pos, _F32)[..., :2])
    return dict(dx_m=d[..., 0], dy_m=d[..., 1], norm_m=jnp.sqrt(jnp.sum(d * d, axis=-1)))


# ----------------------------------------------------------------------------------------------
# Swing energy in the pivot frame (how the vehicle's own motion feeds or drains the swing)
# ----------------------------------------------------------------------------------------------

def derivative_weights(half_width: int) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay weights of the first and second derivative at the centre of 2m+1 samples.

    A least-squares polynomial through samples -m..m, of degree 2 for m = 1 (plain central
    differences, (x[+1] - x[-1]) / 2 and x[+1] - 2 x[0] + x[-1]) and 3 for m >= 2 (a smoothing
    differentiator: exact for cubics, gain 1 - O((w m)^4) on the first and 1 - O((w m)^2) on the
    second derivative at w rad/sample, and white noise averaged over the 2m+1 samples).
    Returns (d1, d2) per sample and per sample^2; divide by dt and dt^2.
    """
    if half_width < 1:
        raise ValueError(f"derivative_weights: half_width must be >= 1, got {half_width}")
    k = np.arange(-half_width, half_width + 1, dtype=np.float64)
    order = 2 if half_width == 1 else 3
    fit = np.linalg.pinv(np.vander(k, order + 1, increasing=True))
    return fit[1], 2.0 * fit[2]


def _apply_weights(x, weights, m: int):
    # sum_j w_j x[k + j] for k = m .. n-m-1 (static slices; no wrap-around).
    n = x.shape[0]
    return sum(float(c) * x[j:n - 2 * m + j] for j, c in enumerate(weights))


@partial(jax.jit, static_argnames=("half_width",))
def pivot_energy(vehicle, payload, dt, length_m, window, valid=None, down=(0.0, 0.0, 1.0),
                 half_width: int = 1, gravity_m_s2=GRAVITY_M_S2):
    """Swing energy in the pivot (vehicle) frame and the power the pivot's motion puts into it.

    Static: `half_width`. `vehicle`, `payload`: (n, 3) positions [m] in any right-handed frame,
    `down` the unit vector of gravity in it ((0, 0, 1) NED, (0, -1, 0) for the Y-up MoCap
    axes). `length_m`: the distance from the vehicle point to the payload at rest (the
    potential is zero there). `window` (n,) bool: the samples to sum over; `valid` (n,) bool,
    optional: measured samples (a derivative whose 2m+1 stencil touches an invalid one is left
    out). Per unit payload mass (the mass cancels in every figure below), with r = payload -
    vehicle: E = 1/2 |r'|^2 + g (L - r . down), and the pivot's pseudo-force power
    P = -a_pivot . r' (the taut cable does no work in that frame; drag and the cable's
    stretch are the rest of dE/dt). Derivatives are Savitzky-Golay (`derivative_weights`):
    `half_width` 1 = central differences (the simulator's 100 Hz truth); a 50 Hz MoCap trace
    needs a wider stencil before the second derivative (m = 5: +-0.1 s).

    Returns dict of float32 scalars:
      pivot_damping_1_s   -sum(P) / (2 sum(E)): the part of the amplitude's decay rate 1/tau
                          the pivot supplies (> 0 damps, < 0 pumps);
      energy_damping_1_s  -sum(dE/dt) / (2 sum(E)): the amplitude decay rate the energy itself
                          shows over the window (same weighting);
      pivot_share         sum(P) / sum(dE/dt): the pivot's part of the energy change (1: all of
                          the decay is the pivot's; 0: none; < 0: the pivot pumps while the
                          swing still decays); NaN where the energy does not change;
      energy_j_kg, power_w_kg  window means of E and P; n (samples summed).
    """
    m = half_width
    veh = jnp.asarray(vehicle, _F32)
    pay = jnp.asarray(payload, _F32)
    n = veh.shape[0]
    if n <= 2 * m + 2:
        raise ValueError(f"pivot_energy: {n} samples are too few for half_width {m}")
    ok = jnp.ones(n, bool) if valid is None else jnp.asarray(valid, bool)
    veh = jnp.where(ok[:, None], veh, 0.0)
    pay = jnp.where(ok[:, None], pay, 0.0)
    dt = jnp.asarray(dt, _F32)
    d1, d2 = derivative_weights(m)
    r = pay - veh
    r_dot = _apply_weights(r, d1, m) / dt
    a_piv = _apply_weights(veh, d2, m) / dt ** 2
    g_dir = jnp.asarray(down, _F32)
    power = -jnp.sum(a_piv * r_dot, axis=-1)
    energy = 0.5 * jnp.sum(r_dot ** 2, axis=-1) + gravity_m_s2 * (length_m - r[m:n - m] @ g_dir)
    # Stencil check by a running count of invalid samples: k is usable if none lies in k-m..k+m.
    bad = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum((~ok).astype(jnp.int32))])
    stencil_ok = (bad[2 * m + 1:] - bad[:n - 2 * m]) == 0
    w = stencil_ok & jnp.asarray(window, bool)[m:n - m]
    # dE/dt by central differences of E, where both neighbours are usable.
    de = (energy[2:] - energy[:-2]) / (2.0 * dt)
    w_de = w[1:-1] & w[2:] & w[:-2]
    sum_p = jnp.sum(jnp.where(w, power, 0.0))
    sum_e = jnp.maximum(jnp.sum(jnp.where(w, energy, 0.0)), 1e-12)
    sum_p_de = jnp.sum(jnp.where(w_de, power[1:-1], 0.0))
    sum_de = jnp.sum(jnp.where(w_de, de, 0.0))
    sum_e_de = jnp.maximum(jnp.sum(jnp.where(w_de, energy[1:-1], 0.0)), 1e-12)
    count = jnp.sum(w)
    return dict(
        pivot_damping_1_s=(-sum_p / (2.0 * sum_e)).astype(_F32),
        energy_damping_1_s=(-sum_de / (2.0 * sum_e_de)).astype(_F32),
        pivot_share=jnp.where(sum_de != 0, sum_p_de / jnp.where(sum_de != 0, sum_de, 1.0),
                              jnp.nan).astype(_F32),
        energy_j_kg=(sum_e / jnp.maximum(count, 1)).astype(_F32),
        power_w_kg=(sum_p / jnp.maximum(count, 1)).astype(_F32),
        n=count.astype(jnp.int32),
    )
