"""Replay: this project's observer (swingjax/sim/observer.py) run on a DataFlash log's own accelerometer.

The observer's input is built as the authors' fork builds it (sensors.disturbance_force with
the fork's mass and thrust model, u = CTUN.ThO); it runs at the log's IMU rate (observer.dt_s
set to the log's interval, `observer_params`) from the log's first sample. Its frequency is held
against the FFT peak of the measured force over the longest hover. What the lower rate costs
against the fork's 100 Hz: docs/models.md, "flightdata/replay.py".
"""

from __future__ import annotations

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np

from swingjax.engine import grid
from swingjax.analysis import metrics
from swingjax.sim import observer, sensors
from swingjax.sim.params import Observer, ParamError, SimParams, check_leaf, replace, with_values
from swingjax.flightdata import FlightDataError, dataflash, logfigures

# The fork's constants (AP_Observer; DESIGN.md "Reference numbers"; export.FORK_* carry the same).
FORK_MASS_KG = 1.4
FORK_THRUST_SCALE_KG = 6.3157
FORK_THRUST_OFFSET_KG = -0.9995
FORK_RATE_HZ = 100.0
TOLERANCE = 0.05       # convergence: within 5 % of the FFT peak ...
HOLD_S = 2.0           # ... for 2 s
FINAL_S = 5.0          # the final estimate: mean of the window's last 5 s
FFT_BAND_HZ = (0.2, 2.0)
# Traces are padded to a multiple of this many samples so that one compiled scan serves every
# log of up to ~5 min at 25 Hz (the padding comes after the data; the scan is causal).
BUCKET = 8192
REQUIRED = ("IMU.AccX", "IMU.AccY", "IMU.AccZ", "CTUN.ThO", "CTUN.Alt")
# The older RLS observer's debug line in MSG (s1_* logs): its frequency in rad/s.
RLS_RE = re.compile(r"RLS\[(\d+)\]: t=([-+0-9.eE]+)s \u03c9=([-+0-9.eE]+)")
# The fork's own disturbance force in MSG ("t=... PL: Fx Fy Fz", N, 10 Hz).
PL_RE = re.compile(r"PL: ([-+0-9.eE]+) ([-+0-9.eE]+) ([-+0-9.eE]+)")


def observer_settings(texts, where: str = "--set") -> dict:
    """`NAME=VALUE` texts -> {observer.<field>: value}. NAME: a sweep name of an observer leaf
    (qw, rmeas, w_init in Hz, ...), an Observer field (q_w, r_meas) or observer.<field>."""
    fields = {f.name for f in dataclasses.fields(Observer)}
    out = {}
    for text in texts:
        try:
            name, v = grid.split_setting(text, where)
        except grid.GridError as e:
            raise ParamError(str(e)) from None
        sw = grid.SWEEPABLE.get(name)
        if sw is not None and not sw.dotted.startswith("observer."):
            raise ParamError(f"{where} {text}: {name} ({sw.dotted}) is not an observer setting; "
                               f"replay runs the observer alone")
        if sw is not None:
            dotted, v = sw.dotted, v * sw.scale
        elif name in fields:
            dotted = f"observer.{name}"
        elif name.startswith("observer.") and name.partition(".")[2] in fields:
            dotted = name
        else:
            valid = sorted((fields - {"dt_s"}) | {k for k, s in grid.SWEEPABLE.items() if s.dotted.startswith("observer.")})
            raise ParamError(f"{where} {text}: unknown observer setting {name!r}; valid: {', '.join(valid)}")
        if dotted == "observer.dt_s":
            raise ParamError(f"{where} {text}: observer.dt_s is the log's sample interval, set by replay")
        with_values(SimParams(), {dotted: v}, where=f"{where} {text}")
        out[dotted] = v
    return out


def observer_params(dt_s: float, settings: dict | None = None, where="--set") -> Observer:
    """The authors' observer at the log's interval, with the fork's mass and thrust model.

    The interval is set after the validation of the rest: a SimParams refuses any other than
    the rollout's control period."""
    check_leaf("observer.dt_s", dt_s, "the log's sample interval")
    values = {"observer.mass_kg": FORK_MASS_KG,
              "observer.k_scale_kg": FORK_THRUST_SCALE_KG, "observer.k_offset_kg": FORK_THRUST_OFFSET_KG}
    values.update(settings or {})
    sources = {k: where for k in (settings or {})}
    return replace(with_values(SimParams(), values, where=sources).observer, dt_s=dt_s)


def log_inputs(log: dataflash.DataFlashLog) -> dict:
    """The observer's input from a log: uniform time grid, body-frame force (n, 3) [N], throttle."""
    imu = log.imu(0)
    t_imu = imu["t_s"].to_numpy()
    if t_imu.size < 10:
        raise FlightDataError(f"{log.path}: only {t_imu.size} IMU samples")
    dt = float(np.median(np.diff(t_imu)))
    n = int(math.floor((t_imu[-1] - t_imu[0]) / dt)) + 1
    t = t_imu[0] + dt * np.arange(n)
    acc = np.stack([np.interp(t, t_imu, imu[c].to_numpy()) for c in ("AccX", "AccY", "AccZ")], axis=1)
    ctun = log.frame("CTUN")
    u = np.interp(t, ctun["t_s"].to_numpy(), ctun["ThO"].to_numpy())
    o = observer_params(dt)
    per_sample = jax.vmap(sensors.disturbance_force, in_axes=(0, 0, None, None, None))
    force = np.asarray(per_sample(jnp.asarray(acc, jnp.float32), jnp.asarray(u, jnp.float32),
                                  o.k_scale_kg, o.k_offset_kg, o), dtype=np.float64)
    return dict(t_s=t, dt_s=dt, force_n=force, throttle=u, max_gap_s=float(np.max(np.diff(t_imu))),
                rate_hz=1.0 / dt)


@jax.jit
def _scan(z, o: Observer):
    def body(state, zk):
        state = observer.step(state, zk, o)
        return state, (observer.freq_hz(state), observer.force_estimate(state, 0.0), observer.amplitude(state))
    _, (f, est, amp) = jax.lax.scan(body, observer.init(o), z)
    return f, est, amp


def run_observer(force_xy, o: Observer) -> dict:
    """The observer over z (n, 2) [N]: frequency [Hz], force estimate d + c [N], amplitude [N] per step."""
    z = np.asarray(force_xy, dtype=np.float32)
    n = z.shape[0]
    padded = np.zeros((BUCKET * max(1, -(-n // BUCKET)), 2), np.float32)
    padded[:n] = z
    f, est, amp = _scan(jnp.asarray(padded), o)
    return dict(freq_hz=np.asarray(f)[:n], force_est_n=np.asarray(est)[:n], amplitude_n=np.asarray(amp)[:n])


def msg_rls(log) -> dict | None:
    """The older RLS observer's frequencies from MSG ("RLS[i]: t=...s ω=W", W in rad/s)."""
    if not log.has("MSG"):
        return None
    msg = log.frame("MSG")
    rows = [(t, float(m.group(3))) for t, s in zip(msg["t_s"], msg["Message"]) if (m := RLS_RE.match(str(s)))]
    if not rows:
        return None
    t, w = np.array(rows).T
    f = w / (2.0 * math.pi)
    return dict(t_s=t, freq_hz=f, n=int(f.size), fixed=bool(np.ptp(f) == 0.0), median_hz=float(np.median(f)))


def msg_fork_input(log, t_s, force_n) -> dict | None:
    """Correlation of the fork's own logged disturbance force (MSG "PL: Fx Fy Fz") with ours."""
    if not log.has("MSG"):
        return None
    msg = log.frame("MSG")
    rows = [(t, *map(float, m.groups())) for t, s in zip(msg["t_s"], msg["Message"]) if (m := PL_RE.search(str(s)))]
    if len(rows) < 10:
        return None
    pl = np.array(rows)
    ours = np.stack([np.interp(pl[:, 0], t_s, force_n[:, k]) for k in range(3)], axis=1)
    corr = [float(np.corrcoef(ours[:, k], pl[:, k + 1])[0, 1]) for k in range(3)]
    return dict(n=len(rows), corr_xyz=corr, rms_diff_n=[float(np.sqrt(np.mean((ours[:, k] - pl[:, k + 1]) ** 2)))
                                                      for k in range(3)])


def replay(log: dataflash.DataFlashLog, settings: dict | None = None, every_s: float = 5.0) -> dict:
    """Run the observer on the log; figures (JSON-ready) and the traces for a plot."""
    inp = log_inputs(log)
    t, dt, force = inp["t_s"], inp["dt_s"], inp["force_n"]
    o = observer_params(dt, settings)
    tr = run_observer(force[:, :2], o)
    segs = logfigures.log_hover_segments(log)
    result = dict(file=str(log.path), rate_hz=inp["rate_hz"], dt_s=dt, fork_rate_hz=FORK_RATE_HZ,
                  max_imu_gap_s=inp["max_gap_s"], hover_segments=segs, settings=settings or {},
                  observer={k: float(getattr(o, k)) for k in ("q_w", "r_meas", "q_d", "q_dd", "q_c",
                                                                  "w_init_rad_s", "w_min_rad_s", "w_max_rad_s",
                                                                  "inn_max_n")})
    result["rls"] = (lambda r: None if r is None else {k: r[k] for k in ("n", "fixed", "median_hz")})(msg_rls(log))
    result["fork_input"] = msg_fork_input(log, t, force)
    traces = dict(t_s=t, force_n=force[:, :2], **tr)
    if not segs:
        result["window"] = None
        result["axes"] = []
        return dict(figures=result, traces=traces)
    w0, w1 = max(segs, key=lambda s: s[1] - s[0])
    sel = (t >= w0) & (t <= w1)
    k0 = int(np.argmax(sel))
    n = int(sel.sum())
    # Convergence is counted from take-off (the first lifting throttle before the window): the
    # observer runs from the start of the log, as onboard, and the swing begins in the air.
    lifting = np.flatnonzero((inp["throttle"] > logfigures.THROTTLE_AIRBORNE) & (t <= t[k0]))
    ka = int(lifting[0]) if lifting.size else k0
    result["window"] = (float(t[k0]), float(t[k0 + n - 1]))
    result["takeoff_s"] = float(t[ka])
    hold = int(round(HOLD_S / dt))
    n_final = min(n, int(round(FINAL_S / dt)))
    band = logfigures.accel_noise(t[sel], force[sel, :2], band_hz=(0.3, 1.0))["band_rms_m_s2"]
    w_lo, w_hi = o.w_min_rad_s / (2 * math.pi), o.w_max_rad_s / (2 * math.pi)
    axes = []
    for k, axis in enumerate(("x", "y")):
        z = force[sel, k]
        peak = float(metrics.fft_peak_hz(z, dt, FFT_BAND_HZ[0], FFT_BAND_HZ[1], pad_to=4 * _pow2(n)))
        est = tr["freq_hz"][ka:k0 + n, k]
        conv = float(metrics.convergence_time(est, peak, dt, TOLERANCE, hold=hold))
        stays = float(metrics.convergence_time(est, peak, dt, TOLERANCE, hold=hold, until_end=True))
        final = float(np.mean(est[-n_final:]))
        axes.append(dict(axis=axis, fft_peak_hz=peak, band_rms_n=float(band[k]),
                         peak_in_clamp=bool(w_lo <= peak <= w_hi),
                         convergence_s=conv, converged=bool(np.isfinite(conv)), stays_from_s=stays,
                         final_hz=final, final_err_pct=100.0 * (final - peak) / peak,
                         amplitude_final_n=float(np.mean(tr["amplitude_n"][sel, k][-n_final:]))))
    result["axes"] = axes
    rows = []
    for tk in np.arange(t[ka], t[k0 + n - 1] + 1e-9, every_s):
        j = int(np.searchsorted(t, tk))
        rows.append(dict(t_s=float(t[j] - t[ka]), freq_x_hz=float(tr["freq_hz"][j, 0]), freq_y_hz=float(tr["freq_hz"][j, 1]),
                         amp_x_n=float(tr["amplitude_n"][j, 0]), amp_y_n=float(tr["amplitude_n"][j, 1])))
    result["table"] = rows
    return dict(figures=result, traces=traces)


def _pow2(n: int) -> int:
    return 1 << max(0, int(n - 1).bit_length())


def _f(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def format_replay(fig: dict) -> str:
    lines = [f"{fig['file']}: observer at {fig['rate_hz']:.1f} Hz, the log's IMU rate (the fork runs it at "
             f"{fig['fork_rate_hz']:.0f} Hz; Q and R are per step, so {fig['fork_rate_hz'] / fig['rate_hz']:.1f}x "
             f"less process noise per second here)"]
    o = fig["observer"]
    lines.append(f"  Q_W {o['q_w']:g}, R_MEAS {o['r_meas']:g}, Q_D {o['q_d']:g}, Q_DD {o['q_dd']:g}, "
                 f"W_INIT {o['w_init_rad_s'] / (2 * math.pi):.3f} Hz, clamp {o['w_min_rad_s'] / (2 * math.pi):.3f}-"
                 f"{o['w_max_rad_s'] / (2 * math.pi):.3f} Hz")
    if fig["window"] is None:
        lines.append("  no airborne hover in this log: nothing to compare")
        return "\n".join(lines)
    a, b = fig["window"]
    lines.append(f"  swing window: the longest hover, t = {a:.1f} .. {b:.1f} s ({b - a:.0f} s); take-off at "
                 f"{fig['takeoff_s']:.1f} s; times below count from take-off")
    for ax in fig["axes"]:
        clamp = "" if ax["peak_in_clamp"] else " (outside the observer's clamp)"
        conv = ("does not converge" if not ax["converged"] else
                "is within 5 % from take-off on (W_INIT)" if ax["convergence_s"] == 0.0 else
                f"converges after {ax['convergence_s']:.1f} s") + \
            ("" if not math.isfinite(ax["stays_from_s"]) else f", stays from {ax['stays_from_s']:.1f} s")
        lines.append(f"  {ax['axis']}: FFT peak {ax['fft_peak_hz']:.3f} Hz{clamp}, 0.3-1 Hz force {ax['band_rms_n']:.3f} N RMS; "
                     f"estimate {conv}; last {FINAL_S:g} s {ax['final_hz']:.3f} Hz ({ax['final_err_pct']:+.1f} %), "
                     f"amplitude {ax['amplitude_final_n']:.2f} N")
    if fig.get("rls"):
        r = fig["rls"]
        lines.append(f"  older RLS observer (MSG): {r['median_hz']:.3f} Hz" + (" fixed (OBS_DIST_FREQ), not estimated"
                                                                             if r["fixed"] else " (median)"))
    if fig.get("fork_input"):
        c = fig["fork_input"]["corr_xyz"]
        lines.append(f"  the fork's own input (MSG PL) against this one: correlation x {c[0]:.2f}, y {c[1]:.2f}, z {c[2]:.3f}")
    peaks = {ax["axis"]: ax["fft_peak_hz"] for ax in fig["axes"]}
    lines.append(f"     t [s]   f_x [Hz]  f_y [Hz]   amp_x [N]  amp_y [N]   (FFT peak x {_f(peaks.get('x'), '.3f')}, "
                 f"y {_f(peaks.get('y'), '.3f')})")
    for r in fig["table"]:
        lines.append(f"  {r['t_s']:8.1f}   {r['freq_x_hz']:7.3f}   {r['freq_y_hz']:7.3f}   {r['amp_x_n']:9.3f}  {r['amp_y_n']:9.3f}")
    return "\n".join(lines)


def replay_file(path, settings: dict | None = None, every_s: float = 5.0) -> dict:
    log = dataflash.read_dataflash(path, types=["IMU", "CTUN", "MSG"], require=REQUIRED)
    out = replay(log, settings, every_s)
    out["figures"]["notes"] = list(log.notes)
    return out
