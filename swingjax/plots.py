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
