"""Pictures where a person would rather look than read (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import hilbert  # noqa: E402

from swingjax import params as P  # noqa: E402
from swingjax.simulation import write_atomic  # noqa: E402


def rollout(trace: dict, figs: dict, params: P.SimParams, path: Path) -> None:
    """d_rel with its envelope and decay fit; EKF frequency against the FFT peak; correction."""
    t = trace["t_s"]
    dx = trace["vehicle_ned"][:, 0] - trace["payload_ned"][:, 0]
    on = float(params.scenario.control_on_s)
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, dx, lw=0.8, label="d_rel,x (vehicle - payload)")
    win = (t >= on) & (t < on + 20.0)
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
    ax[0].set_ylabel("m")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[0].set_title(f"L = {float(params.payload.cable_length_m):g} m, m_L = {float(params.payload.mass_kg):g} kg, "
                    f"k_c = {float(params.damper.kc):g}")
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
                ylabel: str = "") -> None:
    """Median over seeds with its interquartile range against x (one line per value of the
    `group` columns), the paper's mean +- std beside. Medians, because a rollout whose swing
    never decays has tau = inf and a few such seeds make a mean meaningless."""
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    group = [group] if isinstance(group, str) else group
    groups = [(None, summary)] if not group else list(summary.groupby(group))
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "D", "v"]
    firsts = [] if not group else list(dict.fromkeys(summary[group[0]]))
    seconds = [] if not group or len(group) < 2 else list(dict.fromkeys(summary[group[1]]))
    tops = []
    for i, (g, s) in enumerate(groups):
        s = s.sort_values(x)
        g = g if isinstance(g, tuple) or g is None else (g,)
        # Two grouping columns: colour by the first, line style by the second, so a dozen
        # lines stay apart; otherwise one colour per line.
        if g is not None and len(g) == 2 and len(seconds) <= len(styles):
            ci, si = firsts.index(g[0]), seconds.index(g[1])
        else:
            ci, si = i, 0
        label = ("swingjax (median, IQR over seeds)" if g is None else ", ".join(
            f"{k}: {v}" if isinstance(v, str) else f"{k} = {v:g}" for k, v in zip(group, g)))
        med = s[f"{metric}.median"].to_numpy(float)
        lo = med - s[f"{metric}.q25"].to_numpy(float)
        hi = s[f"{metric}.q75"].to_numpy(float) - med
        fin = np.isfinite(med)
        err = np.where(np.isfinite([lo, hi]), [lo, hi], np.nan)
        ax.errorbar(s[x].to_numpy()[fin], med[fin], yerr=np.nan_to_num(err[:, fin], nan=0.0),
                    marker=markers[si], ls=styles[si], capsize=3, color=f"C{ci % 10}", label=label)
        if (~fin).any():  # no decay / never converged: marked at the top of the plot
            ax.plot(s[x].to_numpy()[~fin], np.full((~fin).sum(), np.nan), "^", color=f"C{ci % 10}")
        tops += list(med[fin])
    if reference is not None and len(reference):
        yerr = reference["std"].to_numpy(float) if "std" in reference else None
        yerr = None if yerr is None or np.isnan(yerr).all() else np.nan_to_num(yerr)
        ax.errorbar(reference["x"], reference["mean"], yerr=yerr, marker="s",
                    color="k", ls="--", capsize=3, label="paper (mean +- std, n <= 3)")
        tops += list(reference["mean"].to_numpy(float))
    tops = [t for t in tops if np.isfinite(t)]
    if tops:
        lo_, hi_ = min(0.0, min(tops)), max(tops)
        ax.set_ylim(lo_ - 0.05 * (hi_ - lo_ + 1e-9), hi_ * 1.6 if hi_ > 0 else hi_ + 1)
    ax.set_xlabel(x)
    ax.set_ylabel((ylabel or metric) + "  (missing points: no finite median)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    _save(fig, path)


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
