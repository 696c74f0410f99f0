"""An independent float64 numpy port of the authors' RLS-era observer, written from the firmware's
equations (docs/research-notes.md, "RLS-era AP_Observer"; docs/models.md, "sim/rls_observer.py"),
not from swingjax/sim/rls_observer.py. A plain loop over samples and axes, as the C++ does.

Per body axis i (X, Y, Z), at sample n with time t_n = n dt since the fit was reset:
    x_n      = [sin(w t_n), cos(w t_n), 1]
    e        = y_n - x_n . theta
    Px       = P x_n ;  K = Px / (lambda + x_n . Px)
    theta   += K e
    P_jk     = clip((P_jk - K_j Px_k) / lambda, 0.001, 1000)     every element, off-diagonals too
    predicted force = theta . [sin(w (t_n + T_p)), cos(w (t_n + T_p)), 1]
    zero where |predicted force| (all three axes) < FORCE_THRESHOLD
"""

from __future__ import annotations

import math

import numpy as np

LAMBDA_RANGE = (0.9, 0.9999)      # RLS_MIN_LAMBDA, RLS_MAX_LAMBDA
COV_RANGE = (0.001, 1000.0)       # RLS_MIN_COVARIANCE, RLS_MAX_COVARIANCE
DENOMINATOR_MIN = 1e-12           # the update is skipped below it


def lowpass2p(y, cutoff_hz, sample_hz):
    """ArduPilot's LowPassFilter2p per column (started in steady state on the first sample)."""
    y = np.asarray(y, np.float64)
    if cutoff_hz <= 0.0:
        return y.copy()
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0, a1, a2 = ohm * ohm / c, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    out = np.empty_like(y)
    d1 = d2 = y[0] / (4.0 * b0)
    for n in range(len(y)):
        d0 = y[n] - d1 * a1 - d2 * a2
        out[n] = b0 * d0 + 2.0 * b0 * d1 + b0 * d2
        d1, d2 = d0, d1
    return out


class RLS:
    """The fit of all three axes; `run(forces)` returns per-sample A, B, C and the predictions."""

    def __init__(self, lam=0.98, cov_init=100.0, freq_hz=0.6, dt=0.01, pred_time_s=0.0,
                 force_threshold_n=0.0, filt_cutoff_hz=0.0):
        self.lam = min(max(lam, LAMBDA_RANGE[0]), LAMBDA_RANGE[1])
        self.p0 = min(max(cov_init, COV_RANGE[0]), COV_RANGE[1])
        self.w = 2.0 * math.pi * freq_hz
        self.dt, self.tp = dt, pred_time_s
        self.threshold, self.cutoff = force_threshold_n, filt_cutoff_hz

    def run(self, forces):
        forces = lowpass2p(forces, self.cutoff, 1.0 / self.dt)
        n_samples, n_axes = forces.shape
        theta = np.zeros((n_axes, 3))
        P = np.stack([np.eye(3) * self.p0 for _ in range(n_axes)])
        thetas = np.empty((n_samples, n_axes, 3))
        predicted = np.empty((n_samples, n_axes))
        for n in range(n_samples):
            t = n * self.dt
            x = np.array([math.sin(self.w * t), math.cos(self.w * t), 1.0])
            for i in range(n_axes):
                e = forces[n, i] - x @ theta[i]
                Px = P[i] @ x
                den = self.lam + x @ Px
                if abs(den) < DENOMINATOR_MIN:
                    continue
                K = Px / den
                theta[i] = theta[i] + K * e
                for j in range(3):
                    for k in range(3):
                        P[i, j, k] = min(max((P[i, j, k] - K[j] * Px[k]) / self.lam, COV_RANGE[0]), COV_RANGE[1])
            ahead = self.w * (t + self.tp)
            f = theta @ np.array([math.sin(ahead), math.cos(ahead), 1.0])
            predicted[n] = 0.0 if np.linalg.norm(f) < self.threshold else f
            thetas[n] = theta
        return thetas, predicted
