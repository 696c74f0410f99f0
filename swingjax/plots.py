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
