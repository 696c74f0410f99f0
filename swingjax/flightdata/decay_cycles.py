"""Decay time constant of a short swing from its cycle extrema, honest about how few there are.

`cycle_decay(t, x, valid, freq_hz)` is the logarithmic decrement of the classical pendulum test,
fitted by least squares: the extrema of d_rel,x after the release, each one's distance |e_j - c|
from the swing's centre c (`_centre`, from all the window's extrema), and ln|e_j - c|
regressed on t_j over a matched amplitude band. With `z` it fits the horizontal swing instead:
the largest |d_rel - c| in each half period (the semi-axis of the swing, whatever its plane; the
real swing precesses from x to z). It complements `metrics.decay_fit` (the paper's estimator, a
Hilbert envelope and a residual C from the window's last 20 %), which needs a window of ~6 tau and
a settled tail: a damped release decays in 1-5 cycles, and the 2026-01-13 records end while still
swinging. It runs on real and simulated traces alike (`episodes.swing_figures` calls it for both).

Why extrema and a band. Each extremum is one measurement of the amplitude; the hover's own
disturbances, not marker noise, set their error (a few cm), and as that swing is at the swing's
own frequency its error is coherent over a cycle, which the residuals of three or four extrema do
not show. So the interval combines the regression's residuals with that floor (the median amplitude in the
window's last quarter, after the run: floor_m / (sqrt 2 A_j) on each ln A_j): tau_lo_s..tau_hi_s
is the 68 % interval of the decay rate under Student's t with n - 2 degrees of freedom (1.84
errors for three extrema). Whether there is a decay at all is judged on the residuals alone.
The band keeps the comparison matched: the swing's damping depends on amplitude (air drag, the
damper's angle limit), so every record, real or simulated, is fitted between the same
amplitudes. BAND_M = 0.40 to 0.12 m: the top at or below the first swing after every damped
release (0.38-0.69 m), the floor above the swing the hover itself keeps up (0.02-0.07 m on
2026-01-14, up to 0.1 m on 2026-01-13). The fit spans one contiguous run: from the first
extremum at or below the top to the last before the amplitude first falls below the floor
(an extremum within GUARD_PERIODS of an unmeasured sample is left out; the run goes on across).

A number is refused (tau NaN or inf, `note` says why) where the data do not carry it:
  - "too few cycles": fewer than MIN_EXTREMA extrema or MIN_CYCLES cycles in the run (tau NaN);
  - "no decay" / "grew": the decay rate is within SIGNIFICANCE standard errors (of the fit's
    residuals) of zero, or the
    amplitude grows by more than that, or it never comes down into the band (tau inf);
  - "no decay": the fit takes less than MIN_FALL of the amplitude off over its run (tau inf);
  - "not exponential": the amplitude over the run's last cycle is more than END_TOL times off the
    fitted exponential there, or (five extrema or more) the decay rates of the run's two halves
    differ by more than HALVES_RATIO and SIGNIFICANCE standard errors (a decay that stalls, or a quick transient the line would
    turn into a decay; tau NaN): a fit is kept only where its own end agrees with it.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import find_peaks
from scipy.stats import t as student_t

BAND_M = (0.40, 0.12)    # matched amplitude band [m] (docstring: why these)
MIN_EXTREMA = 3          # a slope and its standard error need three points
MIN_CYCLES = 1.0
SIGNIFICANCE = 2.0       # a decay (or growth) must exceed this many standard errors of its rate
INTERVAL = 0.68          # tau_lo_s..tau_hi_s: this confidence interval of the decay rate
MIN_FALL = 0.2           # a decay must take at least this share of the amplitude off over its run
HALVES_RATIO = 3.0       # the decay rates of the run's two halves within this factor of each other
END_TOL = 1.5            # the last cycle's amplitude / the fit's there must be within [1/END_TOL, END_TOL]
GUARD_PERIODS = 0.1      # an extremum this close (in periods) to an unmeasured sample is not trusted
SMOOTH_PERIODS = 0.05    # half-width of the moving average the extrema are found on (not measured on)


def bridge_gaps(x, ok):
    """x with its unmeasured samples (ok False) linearly bridged (for finding extrema, or a trace to difference)."""
    if ok.all():
        return x
    idx = np.arange(x.size)
    return np.interp(idx, idx[ok], x[ok])


def extrema(x, dt: float, freq_hz: float, valid=None):
    """Indices and values of the alternating extrema of x, found on a short moving average,
    taken from the raw samples; an extremum within GUARD_PERIODS of an unmeasured sample is
    dropped (its peak may lie in the hole)."""
    x = np.asarray(x, float)
    ok = np.isfinite(x) if valid is None else (np.asarray(valid, bool) & np.isfinite(x))
    if ok.sum() < 3:
        return np.zeros(0, int), np.zeros(0)
    xf = bridge_gaps(x, ok)
    per = 1.0 / (freq_hz * dt)                       # samples per period
    h = max(1, int(round(SMOOTH_PERIODS * per)))
    xs = np.convolve(np.pad(xf, h, mode="edge"), np.ones(2 * h + 1) / (2 * h + 1), mode="valid")
    dist = max(1, int(0.3 * per))
    centre = np.median(xf)
    hi, _ = find_peaks(xs - centre, distance=dist)
    lo, _ = find_peaks(centre - xs, distance=dist)
    idx = np.concatenate([hi, lo])
    sign = np.concatenate([np.ones(hi.size), -np.ones(lo.size)])
    order = np.argsort(idx)
    idx, sign = idx[order], sign[order]
    # Alternate: of neighbours with the same sign keep the more extreme one.
    keep_i, keep_s = [], []
    for i, s in zip(idx, sign):
        if keep_s and keep_s[-1] == s:
            if s * xs[i] > s * xs[keep_i[-1]]:
                keep_i[-1] = i
            continue
        keep_i.append(i)
        keep_s.append(s)
    w = max(1, int(round(0.5 * h)))
    guard = max(1, int(round(GUARD_PERIODS * per)))
    out_i, out_v = [], []
    for i, s in zip(keep_i, keep_s):
        lo_, hi_ = max(0, i - guard), min(x.size, i + guard + 1)
        if not ok[lo_:hi_].all() or i - guard < 0 or i + guard >= x.size:
            continue
        seg = x[max(0, i - w):i + w + 1]
        j = max(0, i - w) + int(np.argmax(s * seg))
        out_i.append(j)
        out_v.append(x[j])
    return np.asarray(out_i, int), np.asarray(out_v, float)


def _centre(t, v, half_s):
    """The swing's centre: the median over runs of three neighbouring extrema (half a period
    apart) of c = (e0 e2 - e1^2) / (e0 + e2 - 2 e1), exact for a damped sinusoid about a
    constant c (e_j - c geometric with alternating sign); the midpoint of two neighbours would
    be off by half their amplitudes' difference (20 % of the amplitude at tau 2 s)."""
    if v.size < 3:
        return float(np.mean(v)) if v.size else 0.0
    nb = np.abs(np.diff(t) - half_s) < 0.35 * half_s
    tri = nb[:-1] & nb[1:]
    e0, e1, e2 = v[:-2][tri], v[1:-1][tri], v[2:][tri]
    den = e0 + e2 - 2.0 * e1
    good = np.abs(den) > 1e-9
    cs = (e0 * e2 - e1 * e1)[good] / den[good]
    return float(np.median(cs)) if cs.size else float(np.median(v))


def _freq(t, half_s):
    """Frequency from the extrema times: t_j = t_0 + h_j T / 2 by least squares, h_j the half-cycle
    count (robust to an extremum dropped in a hole)."""
    if t.size < 2:
        return float("nan")
    h = np.rint((t - t[0]) / half_s)
    if np.ptp(h) == 0:
        return float("nan")
    slope = np.polyfit(h, t, 1)[0]
    return float(1.0 / (2.0 * slope))


def _empty(note: str = "") -> dict:
    nan = float("nan")
    return {"tau_s": nan, "tau_lo_s": nan, "tau_hi_s": nan, "rate_1_s": nan, "rate_se_1_s": nan,
            "n": 0, "cycles": 0.0, "t0_s": nan, "t1_s": nan, "amp0_m": nan, "amp1_m": nan,
            "end_ratio": nan, "freq_hz": nan, "floor_m": nan, "note": note}


def _span(amp, a_hi, a_lo):
    """[s, e) of the fitted run: from the first amplitude at or below a_hi to the last before the
    first below a_lo; None when every amplitude is above a_hi."""
    start = np.flatnonzero(amp <= a_hi)
    if start.size == 0:
        return None
    s = int(start[0])
    below = np.flatnonzero(amp[s:] < a_lo)
    return s, s + (int(below[0]) if below.size else amp.size - s)


def _line(t, y):
    """(intercept, slope, standard error of the slope) of y on t by least squares."""
    b, a = np.polyfit(t, y, 1)
    resid = y - (a + b * t)
    dof = max(1, t.size - 2)
    se = float(np.sqrt(np.sum(resid ** 2) / dof / np.sum((t - t.mean()) ** 2)))
    return float(a), float(b), se


def _fit(ts, am, half_cycles, freq_hz, a_hi, a_lo, floor_m=float("nan")) -> dict:
    """The log-linear fit of amplitudes `am` at times `ts` (one run), its checks and refusals;
    `half_cycles` the half-cycle count of each amplitude (for the cycles the run spans);
    `floor_m` the swing the hover keeps up after the run (its error on each amplitude)."""
    out = _empty()
    out["floor_m"] = floor_m
    cycles = float(half_cycles[-1] - half_cycles[0]) / 2.0 if ts.size else 0.0
    out.update(n=int(ts.size), cycles=cycles, freq_hz=freq_hz,
               t0_s=float(ts[0]) if ts.size else float("nan"), t1_s=float(ts[-1]) if ts.size else float("nan"),
               amp0_m=float(am[0]) if am.size else float("nan"), amp1_m=float(am[-1]) if am.size else float("nan"))
    if ts.size == 0:
        out["note"] = f"swing below {a_lo:g} m"
        return out
    if ts.size < MIN_EXTREMA or cycles < MIN_CYCLES:
        out["note"] = (f"too few cycles ({ts.size} extrema over {cycles:.1f} cycles between "
                       f"{a_hi:g} and {a_lo:g} m)")
        return out
    tt = ts - ts[0]
    y = np.log(am)
    a, b, se = _line(tt, y)
    se_all = se
    if np.isfinite(floor_m):
        # The hover's own swing at the swing frequency moves every extremum by floor_m cos(phi),
        # coherently over a cycle, which the residuals of three or four extrema cannot show:
        # its RMS error on ln A_j is floor_m / (sqrt 2 A_j), through the slope's weights.
        w = (tt - tt.mean()) / np.sum((tt - tt.mean()) ** 2)
        se_all = float(np.hypot(se, np.sqrt(np.sum((w * floor_m / (np.sqrt(2.0) * am)) ** 2))))
    rate = -b
    out.update(rate_1_s=rate, rate_se_1_s=se_all)
    last = slice(ts.size - 2, ts.size)                 # the run's last cycle: its two last extrema
    out["end_ratio"] = float(np.exp(np.mean(y[last]) - np.mean(a + b * tt[last])))
    if rate + SIGNIFICANCE * se < 0.0:
        out.update(tau_s=float("inf"), note=f"grew ({1 / -rate:.1f} s growth time)")
        return out
    if rate - SIGNIFICANCE * se <= 0.0:
        out.update(tau_s=float("inf"), note=f"no decay (rate {rate:.3f} +- {se:.3f} 1/s)")
        return out
    if np.exp(-rate * tt[-1]) > 1.0 - MIN_FALL:
        out.update(tau_s=float("inf"), note=f"no decay: the fit falls {100 * (1 - np.exp(-rate * tt[-1])):.0f} % "
                                            f"over its {tt[-1]:.1f} s")
        return out
    if ts.size >= 2 * MIN_EXTREMA - 1:
        # One exponential over the run: its two halves must agree (a swing that drops and then
        # holds, or holds and then drops, is not one decay, whatever the line through it says).
        h = ts.size // 2
        _, b1, se1 = _line(tt[:h + 1], y[:h + 1])
        _, b2, se2 = _line(tt[h:], y[h:])
        r1, r2 = -b1, -b2
        lo_r, hi_r = sorted((r1, r2))
        apart = abs(r1 - r2) > SIGNIFICANCE * np.hypot(se1, se2)
        if apart and hi_r > 0 and (lo_r <= 0 or hi_r / lo_r > HALVES_RATIO):
            out.update(tau_s=float("nan"), note=f"not exponential: decay rate {r1:.3f} 1/s in the run's first half, "
                                                f"{r2:.3f} in its second")
            return out
    # The interval: 68 % of Student's t with n - 2 degrees of freedom (x1.84 of the standard
    # error for three extrema, x1.2 for five), so a fit of few points says how little it knows.
    k = float(student_t.ppf(0.5 + INTERVAL / 2.0, ts.size - 2)) * se_all
    out.update(tau_s=1.0 / rate, tau_lo_s=1.0 / (rate + k),
               tau_hi_s=1.0 / (rate - k) if rate > k else float("inf"))
    if not (1.0 / END_TOL <= out["end_ratio"] <= END_TOL):
        out.update(tau_s=float("nan"), note=f"not exponential: the last cycle is x{out['end_ratio']:.2f} of the fit")
    return out


def cycle_decay(t, x, valid=None, freq_hz: float = float("nan"), band_m=BAND_M, z=None) -> dict:
    """The decay of a swing over its samples (t uniform; the window to fit: release to window end).

    x: d_rel,x; with `z` (d_rel,z) the horizontal amplitude |d_rel - c| is fitted instead, its
    largest value in each half period (the swing's semi-axis whatever its plane and shape).
    `freq_hz`: the swing's frequency for the extrema search (the window's FFT peak); the one
    fitted to the extrema times is returned. Returns tau_s, tau_lo_s / tau_hi_s (the INTERVAL
    confidence interval of the decay rate, Student's t; tau_hi inf where it reaches zero),
    rate_1_s and rate_se_1_s, n (amplitudes fitted), cycles (periods the run spans), t0_s / t1_s
    (the run, on t), amp0_m / amp1_m (measured at its ends), end_ratio (the run's last cycle,
    measured / fitted), freq_hz, floor_m (the median amplitude in the window's last quarter after
    the run, the hover's own swing; NaN where there is none), note ("" when tau stands, else why).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    a_hi, a_lo = float(band_m[0]), float(band_m[1])
    if t.size < 3 or not np.isfinite(freq_hz) or freq_hz <= 0:
        return _empty("no swing frequency")
    dt = float(np.median(np.diff(t)))
    ok = np.isfinite(x) if valid is None else (np.asarray(valid, bool) & np.isfinite(x))
    if z is not None:
        ok = ok & np.isfinite(np.asarray(z, float))
    idx, val = extrema(x, dt, freq_hz, ok)
    half = 0.5 / freq_hz
    if idx.size < MIN_EXTREMA:
        return _empty(f"too few cycles ({idx.size} extrema in the window)")
    te = t[idx]
    # The centre from every extremum of the window, not only the run's: three extrema fix it
    # exactly and would leave the fit no residual to judge itself by.
    c = _centre(te, val, half)
    sp = _span(np.abs(val - c), a_hi, a_lo)
    if sp is None:
        return {**_empty(f"no decay: the swing stays above {a_hi:g} m"), "tau_s": float("inf")}
    f = _freq(te[sp[0]:sp[1]], half) if sp[1] - sp[0] >= 2 else float("nan")
    f = f if np.isfinite(f) and 0.5 * freq_hz < f < 2.0 * freq_hz else float(freq_hz)
    if z is None:
        ts, am = te, np.abs(val - c)
        hc = np.rint((te - te[0]) * 2.0 * f)
    else:
        zz = np.asarray(z, float)
        iz, vz = extrema(zz, dt, freq_hz, ok)
        cz = _centre(t[iz], vz, half) if iz.size else float(np.median(zz[ok]))
        r = np.where(ok, np.hypot(x - c, zz - cz), np.nan)
        blk = max(2, int(round(0.5 / f / dt)))
        ts, am, hc = [], [], []
        first = idx[0] - blk // 2                       # blocks centred on x's half cycles
        if first < 0:
            first -= blk * (first // blk)              # the first whole block in the window
        for k in range((t.size - first) // blk):
            lo_, hi_ = first + k * blk, first + (k + 1) * blk
            if not ok[lo_:hi_].all():
                continue
            j = lo_ + int(np.nanargmax(r[lo_:hi_]))
            ts.append(t[j])
            am.append(r[j])
            hc.append(k)
        ts, am, hc = np.asarray(ts), np.asarray(am), np.asarray(hc, float)
        if ts.size < MIN_EXTREMA:
            return _empty(f"too few cycles ({ts.size} measured half periods in the window)")
    sp = _span(am, a_hi, a_lo)
    if sp is None:
        return {**_empty(f"no decay: the swing stays above {a_hi:g} m"), "tau_s": float("inf")}
    s, e = sp
    # The hover's own swing: the amplitudes in the window's last quarter, after the run.
    late = (ts >= ts[0] + 0.75 * (t[-1] - ts[0])) & (np.arange(ts.size) >= e)
    floor = float(np.median(am[late])) if late.sum() >= 2 else float("nan")
    return _fit(ts[s:e], am[s:e], hc[s:e], f, a_hi, a_lo, floor)
