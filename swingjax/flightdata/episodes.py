"""Hover segments and swing episodes of a MoCap record, and the swing figures of one episode.

`swing_figures` turns positions into the simulator's figures, for real and simulated traces
alike, through the estimators of `swingjax.analysis.metrics` (never a second implementation).
Positions are in MoCap axes (x North, y up, z East) at a uniform rate; d_rel = payload - vehicle.
`analyse` finds the episodes. The episode rules and the handling of invalid samples:
docs/models.md, "flightdata/episodes.py".
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.signal import find_peaks, hilbert

from swingjax.engine.grid import WINDOW_S  # the paper's window: tau over the 20 s after control ON
from swingjax.flightdata import FlightDataError, decay_cycles
from swingjax.flightdata.mocap import EAST_AXIS, NORTH_AXIS, UP_AXIS, MocapRecord, true_runs
from swingjax.sim.params import GRAVITY_M_S2, SimParams

HOOK_BELOW_CG_M = SimParams().airframe.hook_below_cg_m  # the simulator's default hook below the CG
DOWN_MOCAP = (0.0, -1.0, 0.0)   # gravity in MoCap axes (y up)
SMOOTH_S = 0.06                 # Savitzky-Golay half-width of the pivot energy's derivatives
FMIN_HZ, FMAX_HZ = 0.2, 2.0     # evaluate.figures' FFT band
PIVOT_PAD_S = 5.0               # Hilbert transform for the pivot ratio: this much either side

# Episode finder (chosen on the published records; docs/models.md, "flightdata/episodes.py").
MIN_HEIGHT_M = 0.3              # airborne: vehicle this far above its ground level
SETTLE_M = 0.15                 # hover: within this of the segment's median height
MIN_HOVER_S = 10.0
ENVELOPE_S = 2.5                # rolling-max span: longer than one swing period (< 2.1 s here)
MIN_SWING_DEG = 15.0            # a release swings at least this far (the pilot pumps to 40-55)
GROW_RATIO = 0.6                # a pump grows the envelope from below this share of its peak
START_SHARE = 0.1               # a pump starts where the envelope last was this near its dip
MIN_SEPARATION_S = 5.0
MIN_WINDOW_S = 5.0              # a shorter decay is reported, not measured
HANG_SPREAD = 0.1               # payload hangs: 5-95 % spread of the marker distance / median,
HANG_OFFSET = 0.1               # and its median horizontal offset / distance (0.003-0.023 here)
AIRBORNE_SHARE = 0.99           # a record whose payload hangs in this share of its frames never landed


@dataclass(frozen=True)
class Hover:
    start_s: float
    end_s: float
    height_m: float             # median height above the ground level
    marker_distance_m: float    # median |payload - vehicle|
    hanging: bool
    note: str = ""


@dataclass(frozen=True)
class Episode:
    hover: int                  # index into the record's hovers
    pump_start_s: float
    release_s: float
    end_s: float                # next pump's start or the hover's end
    window_s: float             # min(WINDOW_S, end_s - release_s)
    note: str = ""


# ----------------------------------------------------------------------------------------------
# Segmentation (numpy; nothing here is a figure)
# ----------------------------------------------------------------------------------------------

def ground_level_m(rec: MocapRecord) -> float:
    """The vehicle's height on the ground: the 1st percentile of its measured height."""
    y = rec.vehicle[rec.valid_vehicle, UP_AXIS]
    if y.size == 0:
        raise FlightDataError(f"{rec.path}: the vehicle is never measured")
    return float(np.percentile(y, 1.0))


def hover_segments(rec: MocapRecord, min_height_m: float = MIN_HEIGHT_M, settle_m: float = SETTLE_M,
                   min_hover_s: float = MIN_HOVER_S) -> list[Hover]:
    """Airborne stretches, trimmed to where the height has settled within `settle_m` of their
    median (after the climb, before the descent); each says whether the payload hangs."""
    h = pd.Series(rec.vehicle[:, UP_AXIS] - ground_level_m(rec)).ffill().bfill().to_numpy()
    out = []
    runs = true_runs(h > min_height_m)
    if airborne_throughout(rec):
        # No take-off or landing recorded (the damped records): the whole record is airborne,
        # its height over MoCap's floor (y = 0 at calibration).
        h = pd.Series(rec.vehicle[:, UP_AXIS]).ffill().bfill().to_numpy()
        runs = [(0, h.size)]
    for a, b in runs:
        med = float(np.median(h[a:b]))
        near = np.flatnonzero(np.abs(h[a:b] - med) <= settle_m)
        if near.size == 0:
            continue
        s, e = a + near[0], a + near[-1] + 1
        if (e - s) / rec.rate_hz < min_hover_s:
            continue
        v = rec.valid[s:e]
        dist = np.linalg.norm(rec.payload[s:e] - rec.vehicle[s:e], axis=1)[v]
        below = (rec.vehicle[s:e, UP_AXIS] - rec.payload[s:e, UP_AXIS])[v]
        if dist.size < 0.5 * (e - s):
            out.append(Hover(float(rec.t_s[s]), float(rec.t_s[e - 1]), float(np.median(h[s:e])),
                             float("nan"), False, "payload measured in under half the hover"))
            continue
        d_med = float(np.median(dist))
        spread = float(np.percentile(dist, 95) - np.percentile(dist, 5)) / d_med
        rest = np.median((rec.payload[s:e] - rec.vehicle[s:e])[v][:, [NORTH_AXIS, EAST_AXIS]], axis=0)
        off = float(np.hypot(*rest)) / d_med
        hangs = bool(spread < HANG_SPREAD and off < HANG_OFFSET and np.median(below) > 0.5 * d_med)
        note = "" if hangs else (f"payload does not hang (marker distance spread {100 * spread:.0f} %"
                                 f" of {d_med:.2f} m, rest {100 * off:.0f} % of it off the vertical)")
        out.append(Hover(float(rec.t_s[s]), float(rec.t_s[e - 1]), float(np.median(h[s:e])),
                         d_med, hangs, note))
    return out


def airborne_throughout(rec: MocapRecord) -> bool:
    """The payload hangs below the vehicle (by over half their distance) in AIRBORNE_SHARE of
    the measured frames: the record starts and ends in flight (on the ground the payload lies
    beside the vehicle)."""
    v = rec.valid
    if v.sum() < 2:
        return False
    d = np.linalg.norm(rec.payload[v] - rec.vehicle[v], axis=1)
    below = rec.vehicle[v, UP_AXIS] - rec.payload[v, UP_AXIS]
    return bool(np.mean(below > 0.5 * np.median(d)) >= AIRBORNE_SHARE)


def swing_envelope_m(rec: MocapRecord, s: int, e: int) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal swing size for segmentation over [s, e): |d_rel - its median| and its rolling
    max over `ENVELOPE_S` (NaN where no sample was measured in that span)."""
    d = rec.payload[s:e] - rec.vehicle[s:e]
    d = d[:, [NORTH_AXIS, EAST_AXIS]]
    d = d - np.nanmedian(d, axis=0)
    mag = np.sqrt(np.sum(d * d, axis=1))
    span = max(3, int(round(ENVELOPE_S * rec.rate_hz)) | 1)
    return mag, pd.Series(mag).rolling(span, center=True, min_periods=span // 4).max().to_numpy()


def swing_episodes(rec: MocapRecord, hovers: list[Hover] | None = None,
                   window_s: float = WINDOW_S) -> list[Episode]:
    """Pump-then-release episodes in the record's hanging hovers."""
    hovers = hover_segments(rec) if hovers is None else hovers
    out = []
    for i, hv in enumerate(hovers):
        if not hv.hanging:
            continue
        s = int(round(hv.start_s * rec.rate_hz))
        e = int(round(hv.end_s * rec.rate_hz)) + 1
        mag, env = swing_envelope_m(rec, s, e)
        # Peaks on the envelope with dropouts bridged by the last measured level; dips only
        # from measured samples (nanmin), so a dropout can never look like a pump's start.
        env_f = pd.Series(env).ffill().fillna(0.0).to_numpy()
        a_min = hv.marker_distance_m * np.sin(np.radians(MIN_SWING_DEG))
        peaks, _ = find_peaks(env_f, height=a_min, distance=int(MIN_SEPARATION_S * rec.rate_hz))

        def dip(lo, hi):
            seg = env[lo:hi]
            return float(np.nanmin(seg)) if np.isfinite(seg).any() else np.inf

        # Keep peaks that were pumped (grew from below GROW_RATIO of the peak since the last
        # kept one); of two peaks with no such dip between them, the higher one.
        kept = []
        for p in peaks:
            if kept:
                q = kept[-1]
                if dip(q, p) > GROW_RATIO * min(env_f[q], env_f[p]):
                    if env_f[p] > env_f[q]:
                        kept[-1] = p
                    continue
            lo = kept[-1] if kept else 0
            if dip(lo, p) <= GROW_RATIO * env_f[p]:
                kept.append(p)
        # A pump starts where the envelope last left its dip: the last sample before the peak
        # within START_SHARE of the dip-to-peak rise.
        starts = []
        for j, p in enumerate(kept):
            lo = kept[j - 1] if j else 0
            seg = np.where(np.isfinite(env[lo:p]), env[lo:p], np.inf)
            low = seg.min() + START_SHARE * (env_f[p] - seg.min())
            starts.append(lo + int(np.flatnonzero(seg <= low)[-1]))
        half = int(round(ENVELOPE_S * rec.rate_hz / 2))
        for j, p in enumerate(kept):
            lo_r, hi_r = max(0, p - half), min(e - s, p + half + 1)
            near = np.where(np.isfinite(mag[lo_r:hi_r]), mag[lo_r:hi_r], -np.inf)
            rel = lo_r + int(np.argmax(near))
            end = starts[j + 1] if j + 1 < len(kept) else e - s - 1
            avail = (end - rel) / rec.rate_hz
            w = min(window_s, avail)
            note = "" if w >= window_s else (
                f"decay {avail:.1f} s < {window_s:g} s: window shortened" if w >= MIN_WINDOW_S
                else f"decay {avail:.1f} s too short to measure")
            out.append(Episode(i, float(rec.t_s[s + starts[j]]), float(rec.t_s[s + rel]),
                               float(rec.t_s[s + end]), float(w), note))
    return out


def _window(rec: MocapRecord, release: int, end: int, window_s: float) -> tuple[float, str]:
    avail = (end - release) / rec.rate_hz
    w = min(window_s, avail)
    note = "" if w >= window_s else (
        f"decay {avail:.1f} s < {window_s:g} s: window shortened" if w >= MIN_WINDOW_S
        else f"decay {avail:.1f} s too short to measure")
    return float(w), note


def marked_episodes(rec: MocapRecord, hovers: list[Hover], window_s: float = WINDOW_S) -> list[Episode]:
    """One episode per event marker inside a hanging hover (the 2026-01-14 records: the marker is
    the release, mocap_damped/README.md); the pump starts where the envelope last left its dip
    before the marker, as in `swing_episodes` (the hover's start if it never dipped)."""
    out = []
    for m_s in rec.markers_s:
        for i, hv in enumerate(hovers):
            if not (hv.hanging and hv.start_s <= m_s < hv.end_s):
                continue
            s = int(round(hv.start_s * rec.rate_hz))
            e = int(round(hv.end_s * rec.rate_hz)) + 1
            rel = int(round(m_s * rec.rate_hz)) - s
            _, env = swing_envelope_m(rec, s, e)
            seg = np.where(np.isfinite(env[:rel + 1]), env[:rel + 1], np.inf)
            peak = float(np.nanmax(env[max(0, rel - int(ENVELOPE_S * rec.rate_hz)):rel + 1]))
            start = 0
            if np.isfinite(seg).any() and np.isfinite(peak):
                low = seg.min() + START_SHARE * (peak - seg.min())
                start = int(np.flatnonzero(seg <= low)[-1]) if (seg <= low).any() else 0
            w, note = _window(rec, rel, e - s - 1, window_s)
            note = "; ".join(x for x in ("released at the event marker", note) if x)
            out.append(Episode(i, float(rec.t_s[s + start]), float(rec.t_s[s + rel]), float(rec.t_s[e - 1]), w, note))
    return out


def free_start_episode(rec: MocapRecord, hovers: list[Hover], window_s: float = WINDOW_S) -> list[Episode]:
    """A record that starts in flight with the swing already free (the 2026-01-13 records: no
    marker, no pump): one episode released at the largest swing extremum of its first swing
    period, if that swing is at least MIN_SWING_DEG; [] otherwise."""
    if not hovers or not hovers[0].hanging or not airborne_throughout(rec):
        return []
    hv = hovers[0]
    s = int(round(hv.start_s * rec.rate_hz))
    e = int(round(hv.end_s * rec.rate_hz)) + 1
    mag, _ = swing_envelope_m(rec, s, e)
    first = mag[:int(round(ENVELOPE_S * rec.rate_hz))]
    if not np.isfinite(first).any():
        return []
    rel = int(np.nanargmax(first))
    if first[rel] < hv.marker_distance_m * np.sin(np.radians(MIN_SWING_DEG)):
        return []
    w, note = _window(rec, rel, e - s - 1, window_s)
    note = "; ".join(x for x in ("swing free at the record's start (no pump recorded)", note) if x)
    return [Episode(0, float(rec.t_s[s]), float(rec.t_s[s + rel]), float(rec.t_s[e - 1]), w, note)]


# ----------------------------------------------------------------------------------------------
# Figures (the same for real and simulated traces)
# ----------------------------------------------------------------------------------------------

def _pivot_ratio(t, v_pos, d, ok, i0: int, n: int) -> complex:
    """H with v ~ Re(H z) + a + b t over the window's measured samples, z the analytic signal of
    d (its Hilbert transform taken over the window and up to PIVOT_PAD_S either side, so its
    edge artefact falls outside). Exact for v = Re(H z) whatever the swing's envelope, where a
    least-squares fit to one sin/cos pair is biased by the decay (~1/(2 w tau): 4 % at
    tau 3 s, 0.5 Hz)."""
    pad = int(round(PIVOT_PAD_S / (t[1] - t[0])))
    lo, hi = max(0, i0 - pad), min(t.size, i0 + n + pad)
    de = np.where(ok[lo:hi], d[lo:hi] - np.median(d[i0:i0 + n][ok[i0:i0 + n]]), 0.0)
    z = hilbert(de, N=_next_pow2(2 * de.size))[:de.size][i0 - lo:i0 - lo + n]
    v = ok[i0:i0 + n]
    tt = t[i0:i0 + n][v] - t[i0:i0 + n][v].mean()
    a = np.stack([z.real[v], z.imag[v], np.ones_like(tt), tt], axis=1)
    coef, *_ = np.linalg.lstsq(a, v_pos[i0:i0 + n][v], rcond=None)
    return coef[0] - 1j * coef[1]


def _next_pow2(n: int) -> int:
    return 1 << max(0, int(n - 1).bit_length())


def swing_figures(t_s, vehicle, payload, release_s: float, window_s: float = WINDOW_S,
                  valid=None, hook_m: float = HOOK_BELOW_CG_M, band_m=decay_cycles.BAND_M) -> dict:
    """The simulator's swing figures of one decay: window [release_s, release_s + window_s).

    `t_s` (n,) uniform; `vehicle`, `payload` (n, 3) in MoCap axes [m] (NaN allowed where
    `valid` is False); `hook_m` the model's hook below the CG. d_rel = payload - vehicle.
      marker_distance_m   median |payload - vehicle| over the window; cable_length_m =
                          marker_distance_m - hook_m, the model's hook-to-payload length if the
                          vehicle's marker centroid is its CG and the payload a point mass at
                          its marker centroid, the cable hanging from a hook hook_m below;
      pendulum_freq_hz    sqrt(g / marker_distance) / 2 pi, for reference;
      freq_x_hz, freq_z_hz  `metrics.fft_peak_hz` of d_rel,x and d_rel,z over the window
                          (0.2-2 Hz, 8x zero padding as evaluate.figures);
      amplitude0_*        largest |d_rel,x| (x) and |d_rel| (horizontal magnitude) in the swing
                          period after the release, rest offset removed; _deg = asin(A / marker
                          distance);
      tau_s, tau_r2, residual_c_m, end_to_start, n_fit, fit_amplitude_m  `metrics.decay_fit(
                          d_rel,x, dt, start, n_win)` with its defaults: the paper's method (on
                          its d_rel,x); the fit is C + A exp(-t / tau) from the window start;
      tau_mag_s, ...      the same fit of the horizontal swing's amplitude sqrt(env_x^2 +
                          env_z^2) (env: the Hilbert envelopes decay_fit takes of each axis), which
                          follows the energy while precession moves it from x to z; it is handed
                          to decay_fit on a carrier at a quarter of the sample rate, whose Hilbert
                          envelope is that amplitude, so the fit is decay_fit's own;
      pivot_ratio_x, pivot_phase_x_deg  |H| and arg H of the vehicle's x against d_rel,x at the
                          swing: least squares of vehicle x on the in-phase and quadrature parts
                          of d_rel,x (its analytic signal; `_pivot_ratio`) over the window;
                          phase > 0: the vehicle leads. A free vehicle (momentum conserved)
                          moves m_L / (m_Q + m_L) of d_rel in anti-phase (180 deg); a fixed
                          pivot 0 (_z: the same in z);
      pivot_damping_1_s, energy_damping_1_s, pivot_share  `metrics.pivot_energy` over the
                          window, derivatives by a +-SMOOTH_S Savitzky-Golay stencil;
      residual_rms_m      RMS of |d_rel| (rest offset removed) over the window's final 20 %
                          (where decay_fit takes its C): the swing left in hover;
      valid_fraction, dropout_s, longest_dropout_s  the window's measured share, its unmeasured
                          time and longest hole (decay_fit zeroes a hole before the Hilbert
                          transform, which bends the envelope for about a period around it);
      tau_cyc_s, tau_cyc_lo_s, tau_cyc_hi_s, cycles_fit, n_fit_cyc, tau_cyc_note, ...
                          `decay_cycles.cycle_decay` of the horizontal swing amplitude |d_rel -
                          c| over the window, in the amplitude band `band_m` (a short decay's
                          fit: its cycles, its 68 % interval (tau_cyc_lo_s..hi_s), and the reason where
                          it refuses a number; tau_cyc_x_*: the same on d_rel,x alone);
                          freq_cyc_hz from its extrema; fit_t0_s / fit_t1_s its span after the
                          release; pivot_ratio_fit_x, pivot_phase_fit_x_deg the pivot ratio over
                          that span (where the damper acts), as pivot_ratio_x.
    """
    from swingjax.analysis import metrics   # JAX only when figures are computed

    t = np.asarray(t_s, float)
    veh = np.asarray(vehicle, float)
    pay = np.asarray(payload, float)
    if t.ndim != 1 or veh.shape != (t.size, 3) or pay.shape != (t.size, 3):
        raise ValueError(f"swing_figures: t_s (n,), vehicle and payload (n, 3); got {t.shape}, "
                         f"{veh.shape}, {pay.shape}")
    dts = np.diff(t)
    dt = float(np.median(dts))
    if not (dt > 0 and np.all(np.abs(dts - dt) <= 0.01 * dt)):
        raise ValueError("swing_figures: t_s must be uniform (resample the trace first)")
    ok = np.all(np.isfinite(veh), axis=1) & np.all(np.isfinite(pay), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    n_win = int(round(window_s / dt))
    i0 = int(round((release_s - t[0]) / dt))
    if i0 < 0 or i0 + n_win > t.size or n_win < 40:
        raise ValueError(f"swing_figures: window {release_s:g} s + {window_s:g} s is not inside "
                         f"the trace ({t[0]:g}..{t[-1]:g} s)")
    sl = slice(i0, i0 + n_win)
    v = ok[sl]
    if v.sum() < 0.5 * n_win:
        raise ValueError("swing_figures: under half of the window is measured")
    d = pay - veh
    dx, dz = d[sl, NORTH_AXIS], d[sl, EAST_AXIS]
    dx0 = np.where(v, dx, 0.0)
    dist = float(np.median(np.linalg.norm(d[sl], axis=1)[v]))

    decay = {k: float(x) for k, x in metrics.decay_fit(dx0, dt, 0, n_win, valid=v).items()}
    nt = max(1, int(round(metrics.TAIL_FRACTION * n_win)))
    off_x = float(np.median(dx[-nt:][v[-nt:]])) if v[-nt:].any() else float(np.median(dx[v]))
    off_z = float(np.median(dz[-nt:][v[-nt:]])) if v[-nt:].any() else float(np.median(dz[v]))
    nf = _next_pow2(2 * n_win)
    env_x = np.asarray(metrics.hilbert_envelope(np.where(v, dx - off_x, 0.0), n_fft=nf))
    env_z = np.asarray(metrics.hilbert_envelope(np.where(v, dz - off_z, 0.0), n_fft=nf))
    carrier = np.cos(0.5 * np.pi * np.arange(n_win))     # fs / 4
    amp = np.sqrt(env_x ** 2 + env_z ** 2)
    mag = {k: float(x) for k, x in
           metrics.decay_fit(amp * carrier, dt, 0, n_win, valid=v, offset="none").items()}

    pad = 8 * n_win
    fx = float(metrics.fft_peak_hz(np.where(v, dx - dx[v].mean(), 0.0), dt, FMIN_HZ, FMAX_HZ, pad_to=pad))
    fz = float(metrics.fft_peak_hz(np.where(v, dz - dz[v].mean(), 0.0), dt, FMIN_HZ, FMAX_HZ, pad_to=pad))

    per = int(round(1.0 / fx / dt)) if np.isfinite(fx) else int(round(1.0 / dt))
    first = np.zeros(n_win, bool)
    first[:max(1, per)] = True
    first &= v
    ax = np.abs(dx - off_x)
    am = np.hypot(dx - off_x, dz - off_z)
    a0x = float(ax[first].max()) if first.any() else float("nan")
    a0m = float(am[first].max()) if first.any() else float("nan")

    def deg(a):
        return float(np.degrees(np.arcsin(min(1.0, a / dist))))

    def ratio(axis):
        c = _pivot_ratio(t, veh[:, axis], d[:, axis], ok, i0, n_win)
        return float(abs(c)), float(np.degrees(np.angle(c)))

    rx, px = ratio(NORTH_AXIS)
    rz, pz = ratio(EAST_AXIS)

    tw = t[sl] - t[i0]
    cyc = {"": decay_cycles.cycle_decay(tw, dx, v, fx, band_m, z=dz),
           "_x": decay_cycles.cycle_decay(tw, dx, v, fx, band_m)}
    span = cyc[""] if cyc[""]["n"] >= 2 else cyc["_x"]
    if span["n"] >= 2:
        j0 = i0 + int(round(span["t0_s"] / dt))
        nj = int(round((span["t1_s"] - span["t0_s"]) / dt)) + 1
        cf = _pivot_ratio(t, veh[:, NORTH_AXIS], d[:, NORTH_AXIS], ok, j0, nj)
        rfit, pfit = float(abs(cf)), float(np.degrees(np.angle(cf)))
    else:
        rfit = pfit = float("nan")
    cyc_keys = {}
    for sfx, c in cyc.items():
        cyc_keys.update({
            f"tau_cyc{sfx}_s": c["tau_s"], f"tau_cyc{sfx}_lo_s": c["tau_lo_s"],
            f"tau_cyc{sfx}_hi_s": c["tau_hi_s"], f"cycles_fit{sfx}": c["cycles"],
            f"n_fit_cyc{sfx}": int(c["n"]), f"tau_cyc{sfx}_note": c["note"],
            f"amp_fit0{sfx}_m": c["amp0_m"], f"amp_fit1{sfx}_m": c["amp1_m"],
            f"end_ratio_cyc{sfx}": c["end_ratio"]})
    cyc_keys.update(freq_cyc_hz=span["freq_hz"], fit_t0_s=span["t0_s"], fit_t1_s=span["t1_s"],
                    pivot_ratio_fit_x=rfit, pivot_phase_fit_x_deg=pfit)

    m = max(1, int(round(SMOOTH_S / dt)))
    lo, hi = i0 - m, i0 + n_win + m
    idx = np.arange(lo, hi)
    inside = (idx >= 0) & (idx < t.size)
    take = np.clip(idx, 0, t.size - 1)
    ve, pe = np.where(inside[:, None], veh[take], np.nan), np.where(inside[:, None], pay[take], np.nan)
    ok_e = inside & ok[take]
    window = (idx >= i0) & (idx < i0 + n_win)
    en = {k: float(x) for k, x in metrics.pivot_energy(
        np.nan_to_num(ve), np.nan_to_num(pe), dt, dist, window, valid=ok_e, down=DOWN_MOCAP,
        half_width=m).items()}

    tail = np.zeros(n_win, bool)
    tail[-nt:] = True
    tail &= v
    resid = float(np.sqrt(np.mean(am[tail] ** 2))) if tail.any() else float("nan")
    return {
        "release_s": float(release_s),
        "window_s": float(n_win * dt),
        "rate_hz": 1.0 / dt,
        "valid_fraction": float(v.mean()),
        "dropout_s": float((~v).sum() * dt),
        "longest_dropout_s": float(max((b - a for a, b in true_runs(~v)), default=0) * dt),
        "marker_distance_m": dist,
        "cable_length_m": dist - hook_m,
        "pendulum_freq_hz": float(np.sqrt(GRAVITY_M_S2 / dist) / (2 * np.pi)),
        "freq_x_hz": fx,
        "freq_z_hz": fz,
        "amplitude0_x_m": a0x,
        "amplitude0_x_deg": deg(a0x),
        "amplitude0_m": a0m,
        "amplitude0_deg": deg(a0m),
        "tau_s": decay["tau_s"],
        "tau_r2": decay["r2"],
        "residual_c_m": decay["residual_c"],
        "end_to_start": decay["end_to_start"],
        "n_fit": int(decay["n_fit"]),
        "fit_amplitude_m": decay["amplitude0"],
        "tau_mag_s": mag["tau_s"],
        "tau_mag_r2": mag["r2"],
        "residual_c_mag_m": mag["residual_c"],
        "end_to_start_mag": mag["end_to_start"],
        "fit_amplitude_mag_m": mag["amplitude0"],
        "pivot_ratio_x": rx,
        "pivot_phase_x_deg": px,
        "pivot_ratio_z": rz,
        "pivot_phase_z_deg": pz,
        "pivot_damping_1_s": en["pivot_damping_1_s"],
        "energy_damping_1_s": en["energy_damping_1_s"],
        "pivot_share": en["pivot_share"],
        "residual_rms_m": resid,
        "offset_x_m": off_x,
        "offset_z_m": off_z,
        **cyc_keys,
    }


# ----------------------------------------------------------------------------------------------
# A record, end to end
# ----------------------------------------------------------------------------------------------

def analyse(rec: MocapRecord, window_s: float = WINDOW_S) -> dict:
    """Hovers, episodes and each measurable episode's figures (a dict per episode)."""
    hovers = hover_segments(rec)
    if rec.markers_s:
        episodes = marked_episodes(rec, hovers, window_s)
    else:
        episodes = swing_episodes(rec, hovers, window_s)
        if not episodes:
            episodes = free_start_episode(rec, hovers, window_s)
    rows = []
    for ep in episodes:
        row = {"file": rec.path.name, **asdict(ep)}
        if np.isfinite(rec.kc):
            row.update(kc=float(rec.kc), date=rec.manifest.get("date", ""))
        if ep.window_s >= MIN_WINDOW_S:
            hv = hovers[ep.hover]
            s = int(round(hv.start_s * rec.rate_hz))
            e = int(round(hv.end_s * rec.rate_hz)) + 1
            try:
                row.update(swing_figures(rec.t_s[s:e], rec.vehicle[s:e], rec.payload[s:e],
                                         ep.release_s, ep.window_s, valid=rec.valid[s:e]))
            except ValueError as err:
                row["note"] = str(err).removeprefix("swing_figures: ")
        rows.append(row)
    if not any(h.hanging for h in hovers):
        why = "no hover" if not hovers else "; ".join(h.note for h in hovers if h.note)
        note = f"no swing episode: {why}"
    elif not episodes and rec.markers_s:
        note = "no swing episode: no event marker inside a hover with a hanging payload"
    elif not episodes:
        note = "no swing episode: no pumped swing above " f"{MIN_SWING_DEG:g} deg in the hover"
    else:
        note = ""
    out = {"file": rec.path.name, "rate_hz": rec.rate_hz, "duration_s": float(rec.t_s[-1]),
           "dropouts": rec.dropouts, "hovers": hovers, "episodes": rows, "note": note}
    if rec.time_base != "stamps" or rec.markers_s or np.isfinite(rec.kc):
        out.update(time_base=rec.time_base, markers_s=list(rec.markers_s), kc=float(rec.kc))
    return out


def length_groups(distances, rel_gap: float = 0.05) -> np.ndarray:
    """Group label per episode: marker distances closer than `rel_gap` share a group."""
    d = np.asarray(distances, float)
    order = np.argsort(d)
    label = np.empty(d.size, int)
    g = 0
    for j, i in enumerate(order):
        if j and d[i] > d[order[j - 1]] * (1 + rel_gap):
            g += 1
        label[i] = g
    return label


SUMMARY_KEYS = ("freq_x_hz", "freq_z_hz", "amplitude0_x_m", "amplitude0_x_deg", "tau_s",
                "tau_mag_s", "pivot_ratio_x", "pivot_phase_x_deg", "pivot_share",
                "residual_rms_m")


def summary_by_length(rows: list[dict], window_s: float = WINDOW_S) -> list[dict]:
    """Median and min-max of the figures over the episodes of each cable length that were
    measured over the full window (a shorter one biases tau: metrics.decay_fit)."""
    rows = [r for r in rows if np.isfinite(r.get("marker_distance_m", np.nan))]
    if not rows:
        return []
    lab = length_groups([r["marker_distance_m"] for r in rows])
    out = []
    for g in sorted(set(lab)):
        group = [r for r, la in zip(rows, lab) if la == g]
        full = [r for r in group if r["window_s"] >= 0.99 * window_s]
        sel = full or group
        item = {"marker_distance_m": float(np.median([r["marker_distance_m"] for r in sel])),
                "cable_length_m": float(np.median([r["cable_length_m"] for r in sel])),
                "episodes": len(sel), "files": len({r["file"] for r in sel}),
                "shortened": len(group) - len(full), "all_shortened": not full}
        for k in SUMMARY_KEYS:
            x = np.asarray([r.get(k, np.nan) for r in sel], float)
            num = x[~np.isnan(x)]          # inf (no decay) counts in the median, NaN does not
            fin = x[np.isfinite(x)]
            item[k] = {"median": float(np.median(num)) if num.size else float("nan"),
                       "min": float(fin.min()) if fin.size else float("nan"),
                       "max": float(fin.max()) if fin.size else float("nan"),
                       "not_finite": int(x.size - fin.size)}
        out.append(item)
    return out


KC_KEYS = ("tau_cyc_s", "tau_cyc_x_s", "cycles_fit", "tau_s", "tau_mag_s", "freq_x_hz", "freq_cyc_hz",
           "amplitude0_x_m", "pivot_ratio_x", "pivot_phase_x_deg", "pivot_ratio_fit_x",
           "pivot_phase_fit_x_deg")


def _stats(x) -> dict:
    x = np.asarray(x, float)
    num = x[~np.isnan(x)]          # inf (no decay) counts in the median, NaN (refused) does not
    fin = x[np.isfinite(x)]
    return {"median": float(np.median(num)) if num.size else float("nan"),
            "min": float(fin.min()) if fin.size else float("nan"),
            "max": float(fin.max()) if fin.size else float("nan"),
            "n": int(num.size), "not_finite": int(num.size - fin.size), "refused": int(x.size - num.size)}


def summary_by_kc(rows: list[dict]) -> list[dict]:
    """Median [min, max] over the measured episodes of each (date, k_c), for records whose k_c is
    known (their MANIFEST.csv); a refused figure (NaN) is counted, not taken."""
    rows = [r for r in rows if np.isfinite(r.get("kc", np.nan)) and "tau_s" in r]
    out = []
    for key in sorted({(r.get("date", ""), r["kc"]) for r in rows}):
        group = [r for r in rows if (r.get("date", ""), r["kc"]) == key]
        item = {"date": key[0], "kc": key[1], "episodes": len(group), "files": len({r["file"] for r in group}),
                "marker_distance_m": float(np.median([r["marker_distance_m"] for r in group]))}
        for k in KC_KEYS:
            item[k] = _stats([r.get(k, np.nan) for r in group])
        out.append(item)
    return out


def format_kc_summary(summary: list[dict]) -> str:
    """One line per (date, k_c): the short-decay fit's tau, frequency and the vehicle's motion."""
    if not summary:
        return ""
    lines = ["by damper gain (records with a k_c in their MANIFEST.csv): median [min to max] over episodes",
             "  date        k_c   n  tau_cyc s            tau_cyc,x s          cycles  f_x Hz  vehicle x/d_rel (window)"
             "  (fit span)"]

    def rng(st, fmt):
        if st["n"] == 0:
            return "-"
        extra = f", {st['refused']} refused" if st["refused"] else ""
        return f"{_f(st['median'], fmt)} [{_f(st['min'], fmt)}-{_f(st['max'], fmt)}{extra}]"

    for g in summary:
        lines.append(
            f"  {g['date'] or '-':10s}  {g['kc']:.2f}  {g['episodes']:>2d}  {rng(g['tau_cyc_s'], '.2f'):19s}  "
            f"{rng(g['tau_cyc_x_s'], '.2f'):19s}  {_f(g['cycles_fit']['median'], '.1f'):>6s}  "
            f"{_f(g['freq_x_hz']['median'], '.3f')}   {_f(g['pivot_ratio_x']['median'], '.2f')} at "
            f"{_f(g['pivot_phase_x_deg']['median'], '.0f')} deg  ({_f(g['pivot_ratio_fit_x']['median'], '.2f')} at "
            f"{_f(g['pivot_phase_fit_x_deg']['median'], '.0f')} deg)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Printing
# ----------------------------------------------------------------------------------------------

def _f(x, fmt):
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "-"
    if isinstance(x, float) and np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x, fmt)


def format_file(result: dict) -> str:
    """One record: its dropouts and hovers, then a row per episode."""
    lines = [f"{result['file']}: {result['duration_s']:.1f} s at {result['rate_hz']:.2f} Hz; "
             f"{result['dropouts'].summary()}"]
    if "time_base" in result:
        marks = ", ".join(f"{m:.2f}" for m in result["markers_s"])
        lines.append(f"  time base {result['time_base'].replace('_', ' ')}"
                     + (f"; event marker at {marks} s" if marks else "")
                     + f"; k_c {_f(result['kc'], '.2f')}" + ("" if np.isfinite(result["kc"]) else " (not in a MANIFEST.csv)"))
    for i, h in enumerate(result["hovers"]):
        lines.append(f"  hover {i}: {h.start_s:.1f}-{h.end_s:.1f} s at {h.height_m:.2f} m, marker "
                     f"distance {_f(h.marker_distance_m, '.3f')} m" + (f"; {h.note}" if h.note else ""))
    if result["note"]:
        lines.append(f"  {result['note']}")
    if not result["episodes"]:
        return "\n".join(lines)
    head = ("  start  release window  L mark/model   f_x    f_z   A0 m / deg    tau    r2  tau_mag"
            "  pivot x/deg    share  resid  drop s")
    lines.append(head)
    for r in result["episodes"]:
        if "tau_s" not in r:
            lines.append(f"  {r['pump_start_s']:5.1f}  {r['release_s']:6.1f}  {r['window_s']:5.1f}  "
                         f"({r['note']})")
            continue
        lines.append(
            f"  {r['pump_start_s']:5.1f}  {r['release_s']:6.1f}  {r['window_s']:5.1f}"
            f"  {r['marker_distance_m']:.3f}/{r['cable_length_m']:.3f}"
            f"  {_f(r['freq_x_hz'], '.3f')}  {_f(r['freq_z_hz'], '.3f')}"
            f"  {_f(r['amplitude0_x_m'], '.2f')} / {_f(r['amplitude0_x_deg'], '4.1f')}"
            f"  {_f(r['tau_s'], '5.2f')}  {_f(r['tau_r2'], '.2f')}  {_f(r['tau_mag_s'], '5.2f')}"
            f"  {_f(r['pivot_ratio_x'], '.3f')}/{_f(r['pivot_phase_x_deg'], '4.0f')}"
            f"  {_f(r['pivot_share'], '5.2f')}  {_f(r['residual_rms_m'], '.3f')}"
            f"  {_f(r['dropout_s'], '5.2f')}"
            + (f"  ({r['note']})" if r["note"] else ""))
        if "tau_cyc_s" in r:
            lines.append(
                f"         short-decay fit {decay_cycles.BAND_M[0]:g}-{decay_cycles.BAND_M[1]:g} m: tau "
                f"{_tau_cyc(r, '')}; x only {_tau_cyc(r, '_x')}; f {_f(r['freq_cyc_hz'], '.3f')} Hz; vehicle "
                f"x/d_rel over it {_f(r['pivot_ratio_fit_x'], '.3f')} at {_f(r['pivot_phase_fit_x_deg'], '.0f')} deg")
    return "\n".join(lines)


def _tau_cyc(r: dict, sfx: str) -> str:
    tau, note = r[f"tau_cyc{sfx}_s"], r[f"tau_cyc{sfx}_note"]
    if note:
        return f"- ({note})" if not np.isfinite(tau) or np.isnan(tau) else f"{_f(tau, '.2f')} ({note})"
    return (f"{tau:.2f} s [{_f(r[f'tau_cyc{sfx}_lo_s'], '.2f')}, {_f(r[f'tau_cyc{sfx}_hi_s'], '.2f')}] "
            f"over {r[f'cycles_fit{sfx}']:.1f} cycles ({r[f'n_fit_cyc{sfx}']} extrema)")


def format_summary(summary: list[dict]) -> str:
    """Median [min-max] over the full-window episodes of each cable length."""
    if not summary:
        return "no measurable swing episode"
    keys = (("freq_x_hz", ".3f", "f_x Hz"), ("freq_z_hz", ".3f", "f_z Hz"),
            ("amplitude0_x_deg", ".0f", "A0 deg"), ("tau_s", ".2f", "tau s"),
            ("tau_mag_s", ".2f", "tau_mag s"), ("pivot_ratio_x", ".3f", "pivot x"),
            ("pivot_phase_x_deg", ".0f", "phase deg"), ("pivot_share", ".2f", "share"),
            ("residual_rms_m", ".3f", "resid m"))
    lines = ["by cable length: median [min to max] over the episodes with a full window"]
    for g in summary:
        lines.append(f"  L marker {g['marker_distance_m']:.3f} m (model {g['cable_length_m']:.3f} m): "
                     f"{g['episodes']} episode(s) in {g['files']} file(s)"
                     + (", all with a shortened window" if g["all_shortened"] else
                        f", {g['shortened']} with a shortened window left out" if g["shortened"] else ""))
        parts = []
        for k, fmt, name in keys:
            s = g[k]
            extra = f", {s['not_finite']} not finite" if s["not_finite"] else ""
            parts.append(f"{name} {_f(s['median'], fmt)} [{_f(s['min'], fmt)} to {_f(s['max'], fmt)}{extra}]")
        for i in range(0, len(parts), 3):
            lines.append("    " + "; ".join(parts[i:i + 3]))
    return "\n".join(lines)


def to_jsonable(v):
    """Dataclasses to dicts, numpy scalars to Python, NaN and inf to None (JSON has neither)."""
    if hasattr(v, "__dataclass_fields__"):
        return to_jsonable(asdict(v))
    if isinstance(v, dict):
        return {k: to_jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v
