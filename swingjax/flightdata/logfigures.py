"""Figures of a DataFlash log that the simulator can be held against (numpy only, no JAX).

Every estimator takes plain arrays, so the same function applies to a real log and to a simulated
trace sampled as the log samples it: hover segments, the hover throttle, accelerometer noise in
the swing band, and how the attitude follows its target. `log_figures` applies them to one log.
How the irregular log timestamps are resampled and why that biases no figure: docs/models.md,
"flightdata/logfigures.py".
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

# Hover detection defaults (chosen on the published logs; the hover ThO median they give
# matches the manifest's to 0.003 on every log with a hover).
THROTTLE_AIRBORNE = 0.05      # CTUN.ThO above this: motors are lifting (0 on the ground, armed or not)
MIN_HEIGHT_M = 0.3            # above the ground level; below it the payload may still rest on the ground
TARGET_RATE_MAX_M_S = 0.05    # |d DAlt / dt| below this: the pilot is not commanding a climb
GAP_S = 1.0                   # steady runs closer than this are one hover
SETTLE_S = 2.0                # dropped after a hover starts (the end of the take-off climb)
END_TRIM_S = 1.0              # dropped before it ends (the start of the landing)
MIN_HOVER_S = 5.0


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the True runs of a boolean array."""
    m = np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]])
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def hover_segments(t_s, throttle, alt_m, alt_target_m=None, ground_alt_m=None, *,
                   min_height_m=MIN_HEIGHT_M, target_rate_max_m_s=TARGET_RATE_MAX_M_S,
                   gap_s=GAP_S, settle_s=SETTLE_S, end_trim_s=END_TRIM_S, min_duration_s=MIN_HOVER_S):
    """Airborne hover segments [(t_start, t_stop)] in seconds, take-off and landing excluded.

    A sample is in hover when the throttle lifts (> THROTTLE_AIRBORNE), the vehicle is more than
    `min_height_m` above the ground level and the altitude target (CTUN.DAlt) is not moving. The
    vehicle's own climb rate is not used: pumping a swing moves it up and down by 0.3 m/s.
    Ground level: `ground_alt_m`, or the median altitude while the throttle is idle (none in a
    simulated trace that starts in hover: then no height condition). Runs closer than `gap_s`
    merge; `settle_s` and `end_trim_s` are cut from each end; shorter than `min_duration_s` dropped.
    """
    t = np.asarray(t_s, dtype=np.float64)
    thr = np.asarray(throttle, dtype=np.float64)
    alt = np.asarray(alt_m, dtype=np.float64)
    ok = thr > THROTTLE_AIRBORNE
    if ground_alt_m is None and (~ok).any():
        ground_alt_m = float(np.median(alt[~ok]))
    if ground_alt_m is not None:
        ok &= alt - ground_alt_m > min_height_m
    if alt_target_m is not None and t.size > 1:
        rate = np.gradient(np.asarray(alt_target_m, dtype=np.float64), t)
        ok &= np.abs(rate) < target_rate_max_m_s
    merged = []
    for a, b in _runs(ok):
        if merged and t[a] - merged[-1][1] < gap_s:
            merged[-1] = (merged[-1][0], t[b - 1])
        else:
            merged.append((t[a], t[b - 1]))
    return [(float(a + settle_s), float(b - end_trim_s)) for a, b in merged
            if (b - end_trim_s) - (a + settle_s) >= min_duration_s]


def in_windows(t_s, windows) -> np.ndarray:
    t = np.asarray(t_s, dtype=np.float64)
    mask = np.zeros(t.shape, bool)
    for a, b in windows:
        mask |= (t >= a) & (t <= b)
    return mask


def hover_throttle(t_s, throttle, segments) -> float:
    """Median throttle (CTUN.ThO) over the hover segments; NaN without a hover."""
    mask = in_windows(t_s, segments)
    return float(np.median(np.asarray(throttle, dtype=np.float64)[mask])) if mask.any() else float("nan")


def _uniform(t, x, t0, t1, dt):
    """Linear interpolation of x (n, ...) onto a uniform grid t0, t0 + dt, ... <= t1."""
    grid = t0 + dt * np.arange(int(math.floor((t1 - t0) / dt)) + 1)
    x = np.asarray(x, dtype=np.float64).reshape(len(t), -1)
    return grid, np.stack([np.interp(grid, t, x[:, k]) for k in range(x.shape[1])], axis=1)


def _chunks(t, x, windows, dt, nperseg):
    """Uniformly resampled pieces of x inside each window (whole record if windows is None)."""
    t = np.asarray(t, dtype=np.float64)
    windows = [(t[0], t[-1])] if windows is None else windows
    out = []
    for a, b in windows:
        inside = (t >= a) & (t <= b)
        if inside.sum() < 2:
            continue
        _, y = _uniform(t[inside], np.asarray(x)[inside], max(a, t[inside][0]), min(b, t[inside][-1]), dt)
        if len(y) >= nperseg:
            out.append(y)
    return out


def _welch_count(n: int, nperseg: int) -> int:
    step = nperseg // 2
    return (n - nperseg) // step + 1


def _band_integral(f, psd, lo, hi):
    """Integral of psd (..., nf) over [lo, hi] (trapezoid, psd interpolated at the edges)."""
    inner = (f > lo) & (f < hi)
    fs = np.concatenate([[lo], f[inner], [hi]])
    cols = [np.interp(lo, f, row) for row in psd], [np.interp(hi, f, row) for row in psd]
    p = np.concatenate([np.asarray(cols[0])[:, None], psd[:, inner], np.asarray(cols[1])[:, None]], axis=1)
    return np.trapezoid(p, fs, axis=1)


def accel_noise(t_s, accel_xyz, band_hz=(0.3, 1.0), windows=None, segment_s=10.0) -> dict:
    """Accelerometer noise as the log samples it: band RMS and broadband RMS per axis (m/s^2).

    t_s (n,), accel_xyz (n, 3) as logged (irregular times). windows: [(t0, t1)] to use (e.g. hover
    segments), None = all. band_rms: sqrt of the Welch PSD (one-sided, m^2/s^4/Hz; Hann segments of
    `segment_s`, 50 % overlap, averaged over all windows) integrated over band_hz, on the samples
    interpolated onto the median logging interval. broadband_rms: RMS about the mean of the logged
    samples inside the windows (each window's own mean removed).
    """
    t = np.asarray(t_s, dtype=np.float64)
    a = np.asarray(accel_xyz, dtype=np.float64).reshape(len(t), -1)
    if t.size < 4:
        raise ValueError("accel_noise: fewer than 4 samples")
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    lo, hi = band_hz
    if not 0.0 < lo < hi < 0.5 * fs:
        raise ValueError(f"accel_noise: band {band_hz} Hz must lie inside (0, {0.5 * fs:g}) Hz (Nyquist)")
    nperseg = max(8, int(round(segment_s * fs)))
    total, weight = 0.0, 0
    for y in _chunks(t, a, windows, dt, nperseg):
        f, p = signal.welch(y, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                            detrend="constant", scaling="density", axis=0)
        k = _welch_count(len(y), nperseg)
        total, weight = total + k * p, weight + k
    mask = np.ones(t.shape, bool) if windows is None else in_windows(t, windows)
    resid = []
    for w in ([(t[0], t[-1])] if windows is None else windows):
        m = mask & (t >= w[0]) & (t <= w[1])
        if m.any():
            resid.append(a[m] - a[m].mean(axis=0))
    broadband = np.sqrt(np.mean(np.concatenate(resid) ** 2, axis=0)) if resid else np.full(a.shape[1], np.nan)
    if weight == 0:
        band = np.full(a.shape[1], np.nan)
    else:
        band = np.sqrt(_band_integral(f, (total / weight).T, lo, hi))
    return dict(band_hz=(float(lo), float(hi)), band_rms_m_s2=band, broadband_rms_m_s2=broadband,
                fs_hz=fs, n_samples=int(mask.sum()), duration_s=float(mask.sum() * dt),
                welch_segments=int(weight), segment_s=nperseg * dt)


def attitude_tracking(t_s, desired_rad, actual_rad, band_hz=(0.3, 1.5), windows=None, segment_s=12.8) -> dict:
    """How an attitude follows its target (ATT.DesPitch -> Pitch): RMS error and the response.

    The response is the cross-spectral transfer estimate H = P_xy / P_xx (x = target, y =
    attitude; Welch, Hann segments of `segment_s`, 50 % overlap, averaged over the windows) at
    the frequency in band_hz where the target moves most (largest P_xx), with the magnitude-
    squared coherence |P_xy|^2 / (P_xx P_yy) there: near 1 the figures mean something, near 0
    (a target that hardly moves, or a response buried in noise) they do not. lag_s = -phase / (2 pi f);
    tau_s is the first-order lag 1 / (1 + j 2 pi f tau) with that phase (NaN outside -90..0 deg).
    band_gain, band_phase_deg: |H| and the phase of the P_xx-weighted mean of H over the band.
    The default band is the swing band, above the position loop's slow corrections: in flight
    the target comes from a position loop that sees the attitude, so H is the ratio of the
    logged spectra, not the attitude loop's open response (below ~0.3 Hz a disturbance torque
    the position loop answers lowers it, as does a rate loop without I). Compare it with a
    simulated trace through this same function, not with a formula.
    """
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(desired_rad, dtype=np.float64)
    y = np.asarray(actual_rad, dtype=np.float64)
    mask = np.ones(t.shape, bool) if windows is None else in_windows(t, windows)
    err = (x - y)[mask]
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    lo, hi = band_hz
    if not 0.0 < lo < hi <= 0.5 * fs:
        raise ValueError(f"attitude_tracking: band {band_hz} Hz must lie inside (0, {0.5 * fs:g}] Hz (Nyquist)")
    nperseg = max(8, int(round(segment_s * fs)))
    sxx = syy = sxy = 0.0
    weight = 0
    for c in _chunks(t, np.stack([x, y], axis=1), windows, dt, nperseg):
        kw = dict(fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend="constant")
        f, pxx = signal.welch(c[:, 0], **kw)
        _, pyy = signal.welch(c[:, 1], **kw)
        _, pxy = signal.csd(c[:, 0], c[:, 1], **kw)
        k = _welch_count(len(c), nperseg)
        sxx, syy, sxy, weight = sxx + k * pxx, syy + k * pyy, sxy + k * pxy, weight + k
    out = dict(rms_error_rad=float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
               rms_target_rad=float(np.std(x[mask])) if mask.any() else float("nan"),
               fs_hz=fs, band_hz=(float(lo), float(hi)), welch_segments=int(weight),
               freq_hz=float("nan"), gain=float("nan"), phase_deg=float("nan"), lag_s=float("nan"),
               tau_s=float("nan"), coherence=float("nan"), band_gain=float("nan"),
               band_phase_deg=float("nan"))
    if weight == 0:
        return out
    band = (f >= lo) & (f <= hi)
    if not np.max(sxx[band]) > 0.0 or not np.max(syy[band]) > 0.0:
        return out  # a target (or attitude) that does not move in the band: nothing to estimate
    k = np.flatnonzero(band)[np.argmax(sxx[band])]
    h = sxy[k] / sxx[k]
    phase = float(np.angle(h))
    w = 2.0 * math.pi * f[k]
    h_band = np.sum(sxy[band]) / np.sum(sxx[band])  # sum_k P_xx H_k / sum_k P_xx
    out.update(band_gain=float(abs(h_band)), band_phase_deg=math.degrees(float(np.angle(h_band))))
    out.update(freq_hz=float(f[k]), gain=float(abs(h)), phase_deg=math.degrees(phase),
               lag_s=-phase / w, coherence=float(abs(sxy[k]) ** 2 / (sxx[k] * syy[k])),
               tau_s=math.tan(-phase) / w if -math.pi / 2 < phase <= 0.0 else float("nan"))
    return out


# Flown parameters worth seeing beside the figures (PARM names).
FLOWN = ("ATC_INPUT_TC", "ATC_ANG_PIT_P", "ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D",
         "ATC_ACCEL_P_MAX", "PSC_POSXY_P", "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D",
         "INS_ACCEL_FILTER", "MOT_THST_EXPO", "MOT_THST_HOVER", "MOT_HOVER_LEARN",
         "OBS_CORR_GAIN", "OBS_DIST_FREQ")


def log_hover_segments(log) -> list[tuple[float, float]]:
    c = log.frame("CTUN")
    return hover_segments(c["t_s"], c["ThO"], c["Alt"], c["DAlt"] if "DAlt" in c.columns else None)


def log_figures(log) -> dict:
    """All figures of one DataFlashLog (read with at least IMU, ATT, CTUN)."""
    rates = {f"{t}_hz": log.rate_hz(t) for t in ("IMU", "ATT", "CTUN", "PSCN") if log.has(t)}
    c = log.frame("CTUN")
    segments = log_hover_segments(log)
    out = dict(file=log.path.name, rates=rates, hover_segments=segments,
               hover_s=float(sum(b - a for a, b in segments)),
               longest_hover_s=float(max((b - a for a, b in segments), default=0.0)),
               hover_throttle=hover_throttle(c["t_s"], c["ThO"], segments),
               flown={k: log.params[k] for k in FLOWN if k in log.params})
    if not segments:
        return out
    imu = log.imu(0)
    out["accel_noise"] = accel_noise(imu["t_s"], imu[["AccX", "AccY", "AccZ"]], windows=segments)
    att = log.frame("ATT")
    for axis, des, act in (("pitch", "DesPitch", "Pitch"), ("roll", "DesRoll", "Roll")):
        out[f"{axis}_tracking"] = attitude_tracking(att["t_s"], np.radians(att[des]), np.radians(att[act]),
                                                    windows=segments)
    return out


# A swing the pilot pumped and let go: the horizontal specific force is the cable's pull over the
# vehicle's mass (the thrust acts along body z), so its swing-band envelope is the swing's amplitude.
DECAY_BAND_HZ = (0.3, 1.5)
DECAY_MIN_M_S2 = 0.8          # envelope peak that counts as a pumped swing (~25 deg of 0.378 kg under 1.4 kg)
DECAY_WINDOW_S = 20.0
DECAY_REPUMP_RATIO = 0.6      # the window's second half stays below this share of its start: not pumped again
DECAY_MIN_R2 = 0.8


def swing_decays(t_s, accel, fs_hz: float | None = None, start_s: float | None = None) -> list[dict]:
    """Free decays of the swing in one horizontal accelerometer axis (t_s (n,), accel (n,) as logged).

    The series is interpolated onto a uniform grid (the median interval, or fs_hz), band-passed
    (DECAY_BAND_HZ, zero phase) and its Hilbert envelope searched for peaks above DECAY_MIN_M_S2
    (after start_s); from each peak a DECAY_WINDOW_S window that is not pumped again gets
    `metrics.decay_fit` (the paper's tau), the FFT frequency and the starting envelope. Fits with
    r^2 below DECAY_MIN_R2 are dropped.
    """
    from swingjax.analysis import metrics
    t = np.asarray(t_s, float)
    a = np.asarray(accel, float)
    fs = float(fs_hz) if fs_hz else 1.0 / float(np.median(np.diff(t)))
    tu = np.arange(t[0], t[-1], 1.0 / fs)
    n = int(round(DECAY_WINDOW_S * fs))
    if tu.size < 2 * n:
        return []
    y = np.interp(tu, t, a)
    b, c = signal.butter(2, [DECAY_BAND_HZ[0] / (0.5 * fs), DECAY_BAND_HZ[1] / (0.5 * fs)], "band")
    bp = signal.filtfilt(b, c, y - np.mean(y))
    env = np.abs(signal.hilbert(bp))
    half = int(round(2.0 * fs))                 # a peak is the largest within +-2 s
    out, i = [], 0 if start_s is None else int(np.searchsorted(tu, start_s))
    while i < tu.size - n:
        if env[i] > DECAY_MIN_M_S2 and env[i] == env[max(0, i - half):i + half].max() \
                and env[i + n // 2:i + n].max() < DECAY_REPUMP_RATIO * env[i]:
            fit = metrics.decay_fit(bp[i:i + n], 1.0 / fs, 0, n)
            tau, r2 = float(np.asarray(fit["tau_s"])), float(np.asarray(fit["r2"]))
            if r2 >= DECAY_MIN_R2:
                out.append({"start_s": float(tu[i]), "amplitude_m_s2": float(env[i]), "tau_s": tau, "r2": r2,
                            "freq_hz": float(np.asarray(metrics.fft_peak_hz(bp[i:i + n], 1.0 / fs)))})
            i += n
            continue
        i += 1
    return out
