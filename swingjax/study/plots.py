"""Every figure of the project, drawn with matplotlib (no display needed): study plots, region
maps, flight-data figures. Each function draws one figure into a PNG path; only this module
imports matplotlib.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from scipy.signal import hilbert  # noqa: E402

from swingjax.files import write_atomic  # noqa: E402
from swingjax.sim.params import SimParams  # noqa: E402
from swingjax.study import regions  # noqa: E402


def rollout(trace: dict, figs: dict, params: SimParams, path: Path) -> None:
    """d_rel with its envelope and decay fit; EKF frequency against the FFT peak; correction."""
    t = trace["t_s"]
    dx = trace["vehicle_ned"][:, 0] - trace["payload_ned"][:, 0]
    on = float(params.scenario.control_on_s)
    opens = figs.get("window_open_s")   # the let-go of a pumped swing, where later than control ON
    start = float(opens) if opens is not None and np.isfinite(opens) else on
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, dx, lw=0.8, label="d_rel,x (vehicle - payload)")
    win = (t >= start) & (t < start + 20.0)
    if win.sum() > 10:
        w = dx[win] - np.median(dx[win][-max(1, win.sum() // 5):])
        env = np.abs(hilbert(w))
        ax[0].plot(t[win], env, lw=1.0, color="C1", label="Hilbert envelope")
        tau = figs.get("tau_s")
        if tau is not None and np.isfinite(tau):
            c = np.median(env[-max(1, win.sum() // 5):])
            a0 = env[20] if env.size > 20 else env[0]
            tt = t[win] - t[win][0]
            ax[0].plot(t[win], c + (a0 - c) * np.exp(-(tt - tt[min(20, tt.size - 1)]) / tau), "k--", lw=1.0,
                       label=f"fit, tau = {tau:.2f} s")
    ax[0].axvline(on, color="gray", ls=":", lw=1)
    if start != on:
        ax[0].axvline(start, color="C1", ls=":", lw=1, label=f"let-go {start:.2f} s")
    ax[0].set_ylabel("m")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[0].set_title(f"{regions.label('length', float(params.payload.cable_length_m))}, "
                    f"{regions.label('mass', float(params.payload.mass_kg))}, {regions.symbol('kc')} = {float(params.damper.kc):g}")
    ax[1].plot(t, trace["ekf_freq_hz"][:, 0], label="EKF frequency, X")
    ax[1].plot(t, trace["ekf_freq_hz"][:, 1], lw=0.8, alpha=0.6, label="EKF frequency, Y")
    if figs.get("fft_freq_hz") is not None:
        f0 = figs["fft_freq_hz"]
        ax[1].axhline(f0, color="k", ls="--", lw=1, label=f"FFT peak {f0:.3f} Hz")
        ax[1].axhspan(0.95 * f0, 1.05 * f0, color="k", alpha=0.08)
    ax[1].set_ylabel("Hz")
    ax[1].legend(loc="upper right", fontsize=8)
    ax[2].plot(t, np.degrees(trace["corr_rad"][:, 1]), label="pitch correction")
    ax[2].plot(t, np.degrees(trace["corr_rad"][:, 0]), label="roll correction")
    ax[2].plot(t, np.degrees(trace["euler_rad"][:, 1]), lw=0.8, alpha=0.7, label="vehicle pitch")
    ax[2].set_ylabel("deg")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def metric_vs_x(summary, x: str, metric: str, group, path: Path, reference=None,
                ylabel: str = "", excluded_share=None, excluded_max: float = 1.0) -> dict:
    """Median over seeds with its interquartile range against x (one line per value of the
    `group` columns), the paper's mean +- std beside, per group where its rows carry one.

    Medians, because a rollout whose swing never decays makes a mean meaningless; they are over
    the rollouts the statistic can speak for (report.py), and a point with more than
    `excluded_max` of its rollouts left out (`excluded_share`, per summary row: diverged, or no
    decay) is drawn hollow: not comparable. Values with no finite median (no decay, never
    converged) are marked at the top edge and named under the axis, never dropped. Returns what
    the figure says besides its lines: off_axis (names), notes, paper_series (count)."""
    import textwrap
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    group = [group] if isinstance(group, str) else (list(group) if group else None)
    share = (np.zeros(len(summary)) if excluded_share is None
             else np.asarray(excluded_share, dtype=float))
    summary = summary.assign(_share=share)
    groups = [(None, summary)] if not group else list(summary.groupby(group, sort=False))
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "D", "v"]
    firsts = [] if not group else list(dict.fromkeys(summary[group[0]]))
    seconds = [] if not group or len(group) < 2 else list(dict.fromkeys(summary[group[1]]))
    tops, off, hollow_any, colors, open_top = [], [], False, {}, []

    def name(g):
        return ", ".join(f"{k}: {v}" if isinstance(v, str) else f"{k} = {v:g}" for k, v in zip(group, g))

    for i, (g, s) in enumerate(groups):
        s = s.sort_values(x)
        g = g if isinstance(g, tuple) or g is None else (g,)
        # Two grouping columns: colour by the first, line style by the second, so a dozen
        # lines stay apart; otherwise one colour per line.
        if g is not None and len(g) == 2 and len(seconds) <= len(styles):
            ci, si = firsts.index(g[0]), seconds.index(g[1])
        else:
            ci, si = i, 0
        color = f"C{ci % 10}"
        colors[g] = color
        label = "swingjax (median, IQR over seeds)" if g is None else name(g)
        xs = s[x].to_numpy(float)
        med = s[f"{metric}.median"].to_numpy(float)
        with np.errstate(invalid="ignore"):  # inf - inf: no error bar
            lo = med - s[f"{metric}.q25"].to_numpy(float)
            hi = s[f"{metric}.q75"].to_numpy(float) - med
        fin = np.isfinite(med)
        err = np.where(np.isfinite([lo, hi]), [lo, hi], 0.0)
        open_top += [(xv, m, color) for xv, m, h in zip(xs, med, hi) if np.isfinite(m) and np.isposinf(h)]
        hollow = fin & (s["_share"].to_numpy(float) > excluded_max)
        ax.errorbar(xs[fin], med[fin], yerr=err[:, fin], fmt="none", ecolor=color, capsize=3)
        solid = [k for k, j in enumerate(np.flatnonzero(fin)) if not hollow[j]]
        ax.plot(xs[fin], med[fin], ls=styles[si], color=color, marker=markers[si], markevery=solid, label=label)
        if hollow.any():
            hollow_any = True
            ax.plot(xs[hollow], med[hollow], ls="none", marker=markers[si], ms=8, mfc="white", mec=color, mew=1.5)
        shares = s["_share"].to_numpy(float)
        off += [(xv, color, False, f"{x} = {xv:g}" + (f" ({name(g)})" if g is not None else ""),
                 "every rollout diverged (or, for tau, did not decay)" if sh >= 1.0 else v)
                for xv, v, sh in zip(xs[~fin], med[~fin], shares[~fin])]
        tops += list(med[fin])
    if reference is not None and len(reference):
        rgroup = [c for c in (group or []) if c in reference]
        rgroups = [(None, reference)] if not rgroup else list(reference.groupby(rgroup, sort=False))
        for g, r in rgroups:
            g = g if isinstance(g, tuple) or g is None else (g,)
            # the colour of the swingjax line of the same condition, where there is one
            match = [c for k, c in colors.items() if g is None or (k is not None and all(
                _same(k[group.index(col)], v) for col, v in zip(rgroup, g)))]
            color = match[0] if len(match) == 1 else "k"
            mean = r["mean"].to_numpy(float)
            std = r["std"].to_numpy(float) if "std" in r else np.full(len(r), np.nan)
            fin = np.isfinite(mean)
            lab = "paper (mean +- std, n <= 3)" + ("" if g is None else ": " + ", ".join(
                f"{c}: {v}" if isinstance(v, str) else f"{c} = {v:g}" for c, v in zip(rgroup, g)))
            ax.errorbar(r["x"].to_numpy(float)[fin], mean[fin], yerr=np.nan_to_num(std[fin]), marker="s", ms=7,
                        mfc=color, mec="k", ecolor="k", color="k", ls="--", lw=0.8, capsize=3, label=lab)
            off += [(xv, "k", True, f"paper {x} = {xv:g}", v) for xv, v in zip(r["x"].to_numpy(float)[~fin],
                                                                             mean[~fin]) if not np.isnan(v)]
            tops += list(mean[fin] + np.nan_to_num(std[fin]))
    tops = [t for t in tops if np.isfinite(t)]
    if tops:
        lo_, hi_ = min(0.0, min(tops)), max(tops)
        ax.set_ylim(lo_ - 0.05 * (hi_ - lo_ + 1e-9), hi_ * 1.6 if hi_ > 0 else hi_ + 1)
    xs_all = summary[x].to_numpy(float)
    if np.all(xs_all > 0) and xs_all.max() / xs_all.min() > 50:
        ax.set_xscale("log")
    top = ax.get_ylim()[1]
    for xv, color, paper, _, _ in sorted(off, key=lambda o: not o[2]):  # at the top edge, paper's first
        ax.plot([xv], [top], marker="s" if paper else "^", color=color, ms=11 if paper else 7, clip_on=False,
                ls="none", mfc="white" if paper else color)
    for xv, m, color in open_top:  # an interquartile range that reaches never (inf)
        ax.plot([xv, xv], [m, top], color=color, ls=":", lw=1.2)
    notes = []
    if off:  # one clause per reason, so a crowded plot keeps its axes
        reasons = {}
        for _, _, _, what, v in off:
            reasons.setdefault(v if isinstance(v, str) else _num(v), []).append(what)
        shown = [f"{why}: " + ", ".join(whats[:OFF_AXIS_SHOWN]) + (
            f" and {len(whats) - OFF_AXIS_SHOWN} more (the report's table)" if len(whats) > OFF_AXIS_SHOWN else "")
            for why, whats in reasons.items()]
        notes.append("off the axis (marked at the top; no finite median): " + "; ".join(shown))
    if open_top:
        notes.append("dotted: an interquartile range that reaches inf (a quarter or more of the rollouts at inf, "
                     "e.g. never converged)")
    if hollow_any:
        notes.append(f"hollow: more than {excluded_max:.0%} of the rollouts diverged or did not decay "
                     "(median of the rest; not comparable)")
    ax.set_xlabel("\n".join([x] + [textwrap.fill(n, 110) for n in notes]), fontsize=9 if notes else None)
    ax.set_ylabel(ylabel or metric)
    ax.grid(alpha=0.3)
    if len(groups) + (0 if reference is None else 1) > 8:   # many lines: the legend beside the axes
        fig.set_size_inches(12.0, 5.2)
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        ax.legend(fontsize=7)
    _save(fig, path)
    return {"off_axis": [what for _, _, _, what, _ in off], "notes": notes,
            "paper_series": 0 if reference is None or not len(reference) else len(rgroups)}


OFF_AXIS_SHOWN = 4   # names per reason under a plot; the rest are counted


def _same(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return str(a) == str(b)
    return bool(np.isclose(float(a), float(b), rtol=1e-6, atol=0.0))


def _num(v):
    return "n/a" if np.isnan(v) else ("inf" if np.isposinf(v) else "-inf" if np.isneginf(v) else f"{v:.3g}")


def envelopes(runs: list, path: Path) -> None:
    """d_rel,x with Hilbert envelope for representative rollouts: runs = [(label, trace, figs, on_s, win_s)]."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 2.4 * len(runs)), sharex=True, squeeze=False)
    for ax, (label, tr, figs, on, win_s) in zip(axes[:, 0], runs):
        t = tr["t_s"]
        dx = tr["vehicle_ned"][:, 0] - tr["payload_ned"][:, 0]
        ax.plot(t, dx, lw=0.8)
        w = (t >= on) & (t < on + win_s)
        if w.sum() > 10:
            env = np.abs(hilbert(dx[w] - np.mean(dx[w])))
            ax.plot(t[w], env, color="C1", lw=1)
        tau = figs.get("tau_s")
        # A diverged rollout has no decay time, whatever the fit of its window says.
        what = ("diverged" if figs.get("diverged") else
                f"tau = {tau:.2f} s" if tau is not None and np.isfinite(tau) else "no decay")
        ax.set_title(f"{label}: {what}", fontsize=9)
        ax.axvline(on, color="gray", ls=":", lw=1)
        ax.set_ylabel("d_rel,x [m]")
    axes[-1, 0].set_xlabel("time [s]")
    _save(fig, path)


def convergence(runs: list, path: Path) -> None:
    """EKF frequency (X) against each run's FFT peak: runs = [(label, trace, figs)]."""
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for i, (label, tr, figs) in enumerate(runs):
        ax.plot(tr["t_s"], tr["ekf_freq_hz"][:, 0], color=f"C{i}", lw=1, label=label)
        f0 = figs.get("fft_freq_hz")
        if f0 is not None:
            ax.axhline(f0, color=f"C{i}", ls="--", lw=0.8)
            ax.axhspan(0.95 * f0, 1.05 * f0, color=f"C{i}", alpha=0.06)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("EKF frequency X [Hz] (dashed: FFT peak, band: +-5 %)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def mass_gain(runs: list, kc_max: float, path: Path) -> None:
    """Mass estimate against the true payload mass, and the k_c in use: runs = [(label, trace)]."""
    rows = (len(runs) + 1) // 2
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.2 + 0.2 * rows), sharex=True)
    for i, (label, tr) in enumerate(runs):
        ax[0].plot(tr["t_s"], tr["mass_est_kg"], color=f"C{i}", lw=1, label=label)
        ax[0].plot(tr["t_s"], tr["payload_kg"], color=f"C{i}", ls="--", lw=0.8)
        ax[1].plot(tr["t_s"], tr["kc"], color=f"C{i}", lw=1)
    ax[1].axhline(kc_max, color="k", ls=":", lw=1, label=f"kc_max = {kc_max:g}")
    ax[0].set_ylabel("payload mass [kg] (dashed: true)")
    ax[1].set_ylabel(f"{regions.symbol('kc')} in use [{regions.unit('kc')}]")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(fontsize=8, loc="upper right")
    for a in ax:
        a.grid(alpha=0.3)
    # The runs' legend below the axes: the traces fill every corner of both.
    fig.legend(*ax[0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8)
    fig.tight_layout(rect=(0, 0.02 + 0.03 * rows, 1, 1))
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))  # _save would re-lay it out
    plt.close(fig)


def paths_ne(runs: list, path: Path) -> None:
    """North-East trajectories of vehicle, payload and target: runs = [(label, trace)]."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(7, 3.2 * len(runs)), squeeze=False)
    for ax, (label, tr) in zip(axes[:, 0], runs):
        v, p = tr["vehicle_ned"], tr["payload_ned"]
        ax.plot(v[:, 1], v[:, 0], lw=1, label="vehicle")
        ax.plot(p[:, 1], p[:, 0], lw=1, label="payload")
        if "target_ned" in tr:
            ax.plot(tr["target_ned"][:, 1], tr["target_ned"][:, 0], "r--", lw=0.8, label="target")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("East [m]")
        ax.set_ylabel("North [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=8)
    _save(fig, path)


def replay(traces: dict, figs: dict, path: Path) -> None:
    """Observer replay on a flight log: estimated frequency against the FFT peak, and the
    measured force with the estimate (traces and figures of flightdata.replay.replay)."""
    t = traces["t_s"] - (figs.get("takeoff_s") or traces["t_s"][0])
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for k, axis in enumerate(("x", "y")):
        ax[0].plot(t, traces["freq_hz"][:, k], color=f"C{k}", lw=1, label=f"observer frequency, body {axis}")
    for k, a in enumerate(figs.get("axes", [])):
        f0 = a["fft_peak_hz"]
        if np.isfinite(f0):
            ax[0].axhline(f0, color=f"C{k}", ls="--", lw=0.8, label=f"FFT peak {a['axis']} {f0:.3f} Hz")
            ax[0].axhspan(0.95 * f0, 1.05 * f0, color=f"C{k}", alpha=0.07)
    w = figs.get("window")
    if w is not None:
        t0 = figs.get("takeoff_s") or traces["t_s"][0]
        for a in ax:
            a.axvspan(w[0] - t0, w[1] - t0, color="gray", alpha=0.08)
    ax[0].set_ylabel("Hz")
    ax[0].set_title(f"{Path(figs['file']).name}: observer at {figs['rate_hz']:.1f} Hz (shaded: swing window)",
                    fontsize=9)
    ax[0].legend(loc="upper right", fontsize=7)
    for k, axis in enumerate(("x", "y")):
        ax[1].plot(t, traces["force_n"][:, k], color=f"C{k}", lw=0.5, alpha=0.5, label=f"measured m_Q f_{axis}")
        ax[1].plot(t, traces["force_est_n"][:, k], color=f"C{k}", lw=1.2, label=f"estimate d + c, {axis}")
    if w is not None:  # scale to the swing window, not to the touch-down spikes
        inside = (traces["t_s"] >= w[0]) & (traces["t_s"] <= w[1])
        if inside.any():
            top = 1.2 * float(np.max(np.abs(traces["force_n"][inside])))
            ax[1].set_ylim(-top, top)
    ax[1].set_ylabel("N")
    ax[1].set_xlabel("time from take-off [s]")
    ax[1].legend(loc="upper right", fontsize=7)
    _save(fig, path)


def swing_episode(t_s, vehicle, payload, figs: dict, path: Path, valid=None,
                  pump_start_s: float | None = None, title: str = "") -> None:
    """One swing episode (positions in MoCap axes, figures of flightdata.episodes.swing_figures):
    d_rel,x and d_rel,z with the Hilbert envelopes and decay fits over the window, and the
    vehicle's own x motion against d_rel,x scaled by the pivot ratio."""
    t = np.asarray(t_s, float)
    veh, pay = np.asarray(vehicle, float), np.asarray(payload, float)
    ok = np.all(np.isfinite(veh), 1) & np.all(np.isfinite(pay), 1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    d = np.where(ok[:, None], pay - veh, np.nan)
    rel, win = figs["release_s"], figs["window_s"]
    lo = rel - 15.0 if pump_start_s is None else max(pump_start_s - 2.0, rel - 40.0)
    show = (t >= lo) & (t <= rel + win + 2.0)
    inwin = (t >= rel) & (t < rel + win)
    tw = t[inwin] - rel
    n = int(inwin.sum())
    nf = 1 << max(0, int(2 * n - 1).bit_length())

    def env(x, off):
        # As decay_fit: zero where unmeasured; shown only where measured (what the fit uses).
        e = np.abs(hilbert(np.nan_to_num(x - off), N=nf))[:n]
        return np.where(ok[inwin], e, np.nan)

    ex = env(d[inwin, 0], figs["offset_x_m"])
    ez = env(d[inwin, 2], figs["offset_z_m"])
    fig, ax = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    ax[0].plot(t[show], d[show, 0] - figs["offset_x_m"], lw=0.8, color="C0", label="d_rel,x (payload - vehicle)")
    ax[0].plot(t[inwin], ex, lw=1.0, color="C1", label="Hilbert envelope")
    tau = figs["tau_s"]
    if np.isfinite(tau):
        ax[0].plot(t[inwin], figs["residual_c_m"] + figs["fit_amplitude_m"] * np.exp(-tw / tau), "k--",
                   lw=1.0, label=f"fit: tau {tau:.2f} s, r2 {figs['tau_r2']:.2f}, C {figs['residual_c_m']:.3f} m")
    ax[0].set_ylabel("m")
    ax[0].set_title(title + f"  L marker {figs['marker_distance_m']:.3f} m, f_x {figs['freq_x_hz']:.3f} Hz, "
                    f"A0 {figs['amplitude0_x_m']:.2f} m ({figs['amplitude0_x_deg']:.0f} deg)", fontsize=9)
    ax[1].plot(t[show], d[show, 2] - figs["offset_z_m"], lw=0.8, color="C2", label="d_rel,z")
    amp = np.hypot(ex, ez)
    ax[1].plot(t[inwin], amp, lw=1.0, color="C3", label="swing amplitude sqrt(env_x^2 + env_z^2)")
    tm = figs["tau_mag_s"]
    if np.isfinite(tm):
        ax[1].plot(t[inwin], figs["residual_c_mag_m"] + figs["fit_amplitude_mag_m"] * np.exp(-tw / tm), "k--",
                   lw=1.0, label=f"fit: tau_mag {tm:.2f} s")
    ax[1].set_ylabel("m")
    vx = veh[:, 0] - np.nanmedian(veh[inwin, 0])
    ax[2].plot(t[show], vx[show], lw=1.0, color="C4", label="vehicle x - its window median")
    ax[2].plot(t[show], figs["pivot_ratio_x"] * (d[show, 0] - figs["offset_x_m"]), lw=0.8, ls=":", color="C0",
               label=f"{figs['pivot_ratio_x']:.3f} x d_rel,x (vehicle at {figs['pivot_phase_x_deg']:.0f} deg; "
                     f"pivot share of the decay {figs['pivot_share']:.2f})")
    ax[2].set_ylabel("m")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.axvspan(rel, rel + win, color="gray", alpha=0.07)
        a.axvline(rel, color="gray", ls=":", lw=1)
        a.legend(loc="upper right", fontsize=7)
    _save(fig, path)


def flight_overlay(episodes, path: Path) -> None:
    """Real and simulated d_rel,x and vehicle x after the release, one column per cable length.

    `episodes`: rows of `flightdata.validate` (dicts with `trace` and, per gain set, `sim_trace`
    arrays of (t - release, d_rel,x, vehicle x)) for one episode per cable length.
    """
    groups = sorted({r["group"] for r in episodes})
    fig, ax = plt.subplots(2, len(groups), figsize=(4.2 * len(groups), 6.5), squeeze=False, sharex=True)
    style = {"default": ("C1", "-"), "profile": ("C2", "-"), "flown": ("C3", "--")}
    for j, g in enumerate(groups):
        rows = [r for r in episodes if r["group"] == g]
        real = rows[0]["trace"]
        for i in (0, 1):
            ax[i, j].plot(real[0], real[1 + i], color="k", lw=1.0, label=f"flight ({rows[0]['file'][7:22]})")
        for r in rows:
            sim = r.get("sim_trace")
            if sim is None or not np.size(sim):
                continue
            color, ls = style.get(r["gains"], ("C0", "-"))
            for i in (0, 1):
                ax[i, j].plot(sim[0], sim[1 + i], color=color, ls=ls, lw=0.9, label=f"model, {r['gains']} gains")
        ax[0, j].set_title(f"L {rows[0]['marker_distance_m']:.2f} m (marker)", fontsize=10)
        ax[1, j].set_xlabel("time after release [s]")
        for i in (0, 1):
            ax[i, j].axvline(0.0, color="gray", ls=":", lw=1)
            ax[i, j].legend(loc="upper right", fontsize=7)
    ax[0, 0].set_ylabel("d_rel,x = payload - vehicle [m]")
    ax[1, 0].set_ylabel("vehicle x - its median [m]")
    _save(fig, path)


def validation_ratios(summary, path: Path, band=(2.0 / 3.0, 1.5)) -> None:
    """Model / flight per figure and group (ratios on a log axis; angle differences apart)."""
    ratio = summary[summary["compare"] == "ratio"]
    names = list(dict.fromkeys(ratio["gains"]))
    fig, ax = plt.subplots(1, len(names), figsize=(6.5 * len(names), 0.28 * ratio.groupby("gains").size().max() + 1.5),
                           squeeze=False)
    for j, name in enumerate(names):
        rows = ratio[ratio["gains"] == name].reset_index(drop=True)
        y = np.arange(len(rows))
        v = rows["sim_vs_real"].to_numpy(float)
        finite = np.isfinite(v) & (v > 0)
        shown = np.clip(v, 0.02, 50.0)
        ax[0, j].scatter(shown[finite], y[finite], color="C0", s=18, zorder=3)
        off = ~finite
        ax[0, j].scatter(np.full(off.sum(), 50.0), y[off], marker=">", color="C3", s=22, zorder=3,
                         label="not finite (no decay, or no value)")
        ax[0, j].axvspan(*band, color="C2", alpha=0.12, label=f"within x{band[1]:g}")
        ax[0, j].axvline(1.0, color="gray", lw=1)
        ax[0, j].set_xscale("log")
        ax[0, j].set_xlim(0.02, 60.0)
        ax[0, j].set_yticks(y)
        ax[0, j].set_yticklabels([f"{g}: {f}" for g, f in zip(rows["group"], rows["figure"])], fontsize=7)
        ax[0, j].invert_yaxis()
        ax[0, j].set_xlabel("model / flight (medians)")
        ax[0, j].set_title(f"{name} gains", fontsize=10)
        ax[0, j].legend(loc="lower right", fontsize=7)
    _save(fig, path)


# ------------------------------------------------------------------------------------------
# region maps of a sweep (maps.write)
# ------------------------------------------------------------------------------------------

_REGION_COLORS = {"helps": "#2166ac", "neutral": "#f7f7f7", "hurts": "#b2182b",
                  "no decay": "#bdbdbd", "diverged": "#252525"}
_RATIO_LOG2_SPAN = 2.0        # colour scale of the ratio: 1/4 ... 4 (log2 -2 ... 2)
_ANNOTATE_MAX_CELLS = 200     # above this the numbers in the cells are unreadable


def _grid(cells: pd.DataFrame, x: str, y: str, value: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    table = cells.pivot(index=y, columns=x, values=value).sort_index().sort_index(axis=1)
    return table.columns.to_numpy(float), table.index.to_numpy(float), table.to_numpy()


def _ticks(ax, xs, ys, x: str, y: str) -> None:
    ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs], rotation=45 if len(xs) > 8 else 0)
    ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys])
    ax.set_xlabel(regions.label(x))
    ax.set_ylabel(regions.label(y))
    ax.set_xlim(-0.5, len(xs) - 0.5)
    ax.set_ylim(-0.5, len(ys) - 0.5)


def _contour(ax, field: np.ndarray, level: float, **style) -> bool:
    """Contour at `level` in cell-index coordinates, when the level lies inside the field."""
    finite = field[np.isfinite(field)]
    if field.shape[0] < 2 or field.shape[1] < 2 or finite.size == 0:
        return False
    if not (finite.min() < level < finite.max()):
        return False
    ax.contour(np.arange(field.shape[1]), np.arange(field.shape[0]), field, levels=[level], **style)
    return True


def _save_figure(fig: Figure, path: Path, warning: str = "") -> Path:
    """A region map; `warning` (a map drawn with --force from runs that failed a provenance check)
    is printed in red across its foot, so the picture never travels without it."""
    fig.tight_layout()
    if warning:
        fig.subplots_adjust(bottom=0.16)
        fig.text(0.01, 0.01, f"WARNING (drawn with --force): {warning}", color="red", fontsize=7,
                 ha="left", va="bottom", wrap=True)
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return path


def ratio_heatmap(ratios: pd.DataFrame, axis: str, bound: pd.DataFrame, path: Path, warning: str = "") -> Path:
    cells = regions.worst_case(ratios, ["kc", axis])
    xs, ys, ratio = _grid(cells, "kc", axis, "ratio")
    _, _, region = _grid(cells, "kc", axis, "region")
    with np.errstate(divide="ignore"):  # a ratio of 0 (swing gone at once) shades as the best colour
        shade = np.clip(np.log2(np.where(np.isnan(ratio), np.inf, ratio)), -_RATIO_LOG2_SPAN, _RATIO_LOG2_SPAN)
    fig = Figure(figsize=(1.2 + 0.75 * max(len(xs), 4), 1.6 + 0.5 * max(len(ys), 3)))
    ax = fig.add_subplot()
    image = ax.imshow(np.where(np.isin(region, ["diverged", "no decay"]), np.nan, shade), origin="lower",
                      cmap="RdBu_r", vmin=-_RATIO_LOG2_SPAN, vmax=_RATIO_LOG2_SPAN, aspect="auto")
    for name in ("diverged", "no decay"):
        mask = np.where(region == name, 1.0, np.nan)
        ax.imshow(mask, origin="lower", cmap=_single_color(_REGION_COLORS[name]), aspect="auto",
                  vmin=0, vmax=1)
    if ratio.size <= _ANNOTATE_MAX_CELLS:
        for (j, i), r in np.ndenumerate(ratio):
            text = "div" if region[j, i] == "diverged" else ("none" if np.isnan(r) else f"{r:.2g}")
            color = "w" if region[j, i] == "diverged" else _text_color(image, shade[j, i])
            ax.text(i, j, text, ha="center", va="center", fontsize=7, color=color)
    # Diverged and no-decay cells count as "hurts" for the line, so it encloses where the damper helps.
    _contour(ax, np.where(np.isin(region, ["diverged", "no decay"]), _RATIO_LOG2_SPAN, shade), 0.0,
             colors="k", linewidths=1.5)
    # The extracted boundary: a step line just right of the largest safe k_c of each row.
    safe_idx = [np.searchsorted(xs, v) if np.isfinite(v) else -1 for v in bound["largest_safe_kc"]]
    rows_idx = [np.searchsorted(ys, v) for v in bound[axis]]
    for i, j in zip(safe_idx, rows_idx):
        ax.plot([i + 0.5, i + 0.5], [j - 0.5, j + 0.5], color="#ffb000", lw=3)
    _ticks(ax, xs, ys, "kc", axis)
    bar = fig.colorbar(image, ax=ax, ticks=[-2, -1, 0, 1, 2])
    bar.ax.set_yticklabels(["1/4", "1/2", "1", "2", "4"])
    bar.set_label("tau_on / tau_off")
    handles = [Patch(color=_REGION_COLORS[n], label=n) for n in ("helps", "hurts", "diverged", "no decay")]
    handles += [Patch(facecolor="none", edgecolor="k", label="ratio = 1"),
                Patch(color="#ffb000", label="largest safe k_c")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.25, 1.0), frameon=False)
    aggregated = cells["aggregated"].iloc[0]
    ax.set_title(f"tau ratio over k_c and {regions.label(axis)}" + (f"\nworst case over {aggregated}" if aggregated else ""),
                 fontsize=9)
    return _save_figure(fig, path, warning)


def _text_color(image, value) -> str:
    """Black on light cells, white on dark ones (luminance of the cell's colour)."""
    if not np.isfinite(value):
        return "k"
    r, g, b, _ = image.cmap(image.norm(value))
    return "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"


def _single_color(color: str):
    from matplotlib.colors import ListedColormap
    return ListedColormap([color])


def ratio_line(ratios: pd.DataFrame, bound: pd.DataFrame, path: Path, warning: str = "") -> Path:
    curve = regions.worst_case(ratios, ["kc"])
    kc = curve["kc"].to_numpy(float)
    shown = np.clip(np.where(np.isnan(curve["ratio"]), np.inf, curve["ratio"]), 0.0, 4.0)
    fig = Figure(figsize=(6.5, 4.0))
    ax = fig.add_subplot()
    ax.axhspan(1 - regions.NEUTRAL_BAND, 1 + regions.NEUTRAL_BAND, color="k", alpha=0.08, label="neutral band")
    ax.axhline(1.0, color="k", lw=1)
    ax.plot(kc, shown, "o-", color="C0", label="tau_on / tau_off (values > 4 drawn at 4)")
    for name in ("hurts", "diverged", "no decay"):
        sel = (curve["region"] == name).to_numpy()
        if sel.any():
            ax.plot(kc[sel], shown[sel], "X", ms=9, color=_REGION_COLORS[name], label=name, ls="none")
    safe = float(bound["largest_safe_kc"].iloc[0])
    if np.isfinite(safe):
        ax.axvline(safe, color="#ffb000", lw=2, ls="--", label=f"largest safe k_c = {safe:g}")
    ax.set_xlabel(regions.label("kc"))
    ax.set_ylabel("tau_on / tau_off")
    aggregated = curve["aggregated"].iloc[0]
    ax.set_title("tau ratio over k_c" + (f" (worst case over {aggregated})" if aggregated else ""), fontsize=9)
    ax.legend(fontsize=7)
    return _save_figure(fig, path, warning)


def convergence_map(conv: pd.DataFrame, bound: pd.DataFrame, path: Path, warning: str = "") -> Path:
    cells = regions.convergence_worst(conv, ["qw", "length"])
    xs, ys, rate = _grid(cells, "qw", "length", "convergence_rate")
    _, _, time = _grid(cells, "qw", "length", "median_convergence_time_s")
    _, _, err = _grid(cells, "qw", "length", "median_abs_error_pct")
    time = np.where(np.isfinite(time), time, np.nan)
    err = np.where(np.isfinite(err), err, np.nan)
    panels = [("convergence rate", rate, rate, dict(cmap="viridis", vmin=0, vmax=1), "{:.2f}"),
              ("median convergence time [s] (grey: never)", time, time, dict(cmap="magma_r"), "{:.3g}"),
              ("median |EKF - FFT| [%] (log colour)", np.log10(np.clip(err, 1e-2, None)), err,
               dict(cmap="magma_r"), "{:.2g}")]
    fig = Figure(figsize=(3 * (1.6 + 0.55 * max(len(xs), 4)), 1.8 + 0.45 * max(len(ys), 3)))
    for k, (title, shade, shown, style, fmt) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1)
        ax.set_facecolor(_REGION_COLORS["no decay"])
        image = ax.imshow(shade, origin="lower", aspect="auto", **style)
        bar = fig.colorbar(image, ax=ax, fraction=0.05)
        if k == 2:
            bar.set_label("log10 %")
        if shown.size <= _ANNOTATE_MAX_CELLS:
            for (j, i), v in np.ndenumerate(shown):
                ax.text(i, j, "never" if np.isnan(v) else fmt.format(v), ha="center", va="center",
                        fontsize=6, color=_text_color(image, shade[j, i]))
        _contour(ax, rate, regions.CONVERGED_RATE_MIN, colors="w" if k == 0 else "k", linewidths=1.5)
        for value, shortest in zip(bound["qw"], bound["shortest_converging_length_m"]):
            i = np.searchsorted(xs, value)
            j = np.searchsorted(ys, shortest) if np.isfinite(shortest) else len(ys)
            ax.plot([i - 0.5, i + 0.5], [j - 0.5, j - 0.5], color="#ffb000", lw=3)
        _ticks(ax, xs, ys, "qw", "length")
        ax.set_title(title, fontsize=8)
    aggregated = bound["aggregated"].iloc[0] if len(bound) else ""
    fig.suptitle("EKF convergence over Q_W and L; orange: shortest L converging in >= 50 % of seeds"
                 + (f"; worst case over {aggregated}" if aggregated else ""), fontsize=9)
    return _save_figure(fig, path, warning)


def convergence_line(conv: pd.DataFrame, axis: str, bound: pd.DataFrame, path: Path, warning: str = "") -> Path:
    cells = regions.convergence_worst(conv, [axis])
    x = cells[axis].to_numpy(float)
    fig = Figure(figsize=(11, 3.4))
    series = [("convergence rate", cells["convergence_rate"]),
              ("median convergence time [s]", cells["median_convergence_time_s"]),
              ("median |EKF - FFT| [%]", cells["median_abs_error_pct"])]
    for k, (title, y) in enumerate(series):
        ax = fig.add_subplot(1, 3, k + 1)
        y = y.to_numpy(float)
        ax.plot(x, np.where(np.isfinite(y), y, np.nan), "o-")
        never = ~np.isfinite(y)
        if never.any():
            top = np.nanmax(np.where(never, np.nan, y)) * 1.1 if (~never).any() else 1.0
            ax.plot(x[never], np.full(never.sum(), top), "X", color="C3", ls="none",
                    label="never converged (drawn at the top)")
            ax.legend(fontsize=7)
        if k == 0:
            ax.axhline(regions.CONVERGED_RATE_MIN, color="#ffb000", lw=2, ls="--")
            ax.set_ylim(-0.05, 1.05)
            shortest = bound["shortest_converging_length_m"].to_numpy(float)
            if axis == "length" and len(shortest) == 1 and np.isfinite(shortest[0]):
                ax.axvline(shortest[0], color="#ffb000", lw=2, label=f"shortest converging L = {shortest[0]:g} m")
                ax.legend(fontsize=7)
        if axis == "qw":
            ax.set_xscale("log")
        ax.set_xlabel(regions.label(axis))
        ax.set_title(title, fontsize=9)
    aggregated = [c for c in conv.columns if c in regions.sweep_names() and c != axis and conv[c].nunique() > 1]
    fig.suptitle(f"EKF convergence over {regions.label(axis)}"
                 + (f" (worst case over {','.join(aggregated)})" if aggregated else ""), fontsize=9)
    return _save_figure(fig, path, warning)


def tau_vs_kc(flights, model, path: Path, figure: str = "tau_cyc_x_s", nominal_kg: float | None = None,
              title: str = "") -> None:
    """The damped records' decay time constant against k_c: each flight (dots, its 68 % interval
    where the fit gives one) and the model's median over records x seeds with its 16-84 % band,
    one line per payload mass (`nominal_kg` bold). `flights`: one row per record (kc, date,
    `figure`, `figure`'s _lo/_hi); `model`: damped.summary's rows of `figure`. A refused fit (NaN)
    is not drawn; the count of refusals is in the legend."""
    flights = pd.DataFrame(flights)
    model = pd.DataFrame(model)
    lo_k, hi_k = figure.replace("_s", "_lo_s"), figure.replace("_s", "_hi_s")
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for j, (date, g) in enumerate(flights.groupby("date", sort=True) if len(flights) else []):
        x = g["kc"].to_numpy(float) + 0.002 * (j - 0.5)
        y = g[figure].to_numpy(float)
        fin = np.isfinite(y)
        refused = int((~fin).sum())
        if lo_k in g and hi_k in g:
            lo = np.where(fin, y - g[lo_k].to_numpy(float), np.nan)
            hi = np.where(fin, np.minimum(g[hi_k].to_numpy(float), 3 * np.nanmax(y[fin], initial=1.0)) - y, np.nan)
            ax.errorbar(x[fin], y[fin], yerr=[lo[fin], hi[fin]], fmt="o", ms=5, capsize=3, lw=0.8,
                        color=f"C{j}", label=f"flights {date}" + (f" ({refused} refused)" if refused else ""))
        else:
            ax.plot(x[fin], y[fin], "o", color=f"C{j}", label=f"flights {date}")
    tops = []
    if len(model):
        masses = sorted(model["mass_kg"].unique())
        nominal = nominal_kg if nominal_kg is not None else masses[len(masses) // 2]
        for (date, mass), g in model.groupby(["date", "mass_kg"], sort=True):
            g = g.sort_values("kc")
            bold = abs(mass - nominal) < 1e-9
            ls = "-" if date == sorted(model["date"].unique())[-1] else "--"
            color = "k" if bold else plt.cm.viridis((mass - 0.2) / 0.3)
            ax.plot(g["kc"], g["sim_median"], ls, marker="s" if bold else None, ms=4, lw=2.0 if bold else 0.9,
                    color=color, label=f"model {date}, m_L {mass:g} kg" + (" (median, 16-84 %)" if bold else ""))
            if bold:
                ax.fill_between(g["kc"], g["sim_p16"], g["sim_p84"], color="k", alpha=0.12, lw=0)
            top = np.isinf(g["sim_median"].to_numpy(float))
            if top.any():      # no decay: drawn at the top edge
                tops.append((g["kc"].to_numpy(float)[top], color))
    ymax = ax.get_ylim()[1]
    for x, color in tops:
        ax.plot(x, np.full(x.size, 0.97 * ymax), "^", color=color, ms=7, mfc="none",
                label="model: no decay" if not any(h.get_label() == "model: no decay" for h in ax.lines) else None)
    ax.set_xlabel("k_c [rad/(m/s^2)]")
    ax.set_ylabel(f"{figure} [s]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"decay time constant against the damper gain ({figure})", fontsize=9)
    ax.legend(fontsize=6.5, loc="upper right")
    _save(fig, path)
