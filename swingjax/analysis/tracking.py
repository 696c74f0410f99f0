"""How closely the observer can follow a swing that decays: its linear steady state.

With the frequency frozen the EKF is a fixed linear filter once P has settled: `steady_state`
(from scipy's discrete Riccati equation, float64), `response` (its gain and phase on a swing
decaying at rate sigma), `follow_limit_1_s` and `settle_time_s`. A design tool, not part of the
jitted loop; the clip and the gates are left out. The derivation: docs/models.md,
"analysis/tracking.py".
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from swingjax.sim.params import Observer


def matrices(p: Observer, omega_rad_s: float):
    """F (3x3, the symplectic map at omega), H (1x3), Q (3x3), R (1x1), float64."""
    dt = float(p.dt_s)
    w2 = float(omega_rad_s) ** 2
    F = np.array([[1.0 - dt * dt * w2, dt, 0.0], [-dt * w2, 1.0, 0.0], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 1.0]])
    Q = np.diag([float(p.q_d), float(p.q_dd), float(p.q_c)])
    R = np.array([[float(p.r_meas)]])
    return F, H, Q, R


def steady_state(p: Observer, omega_rad_s: float):
    """Predicted covariance P- (after P = F P F^T + Q, as observer.py), gain K (3,), A = (I-KH)F."""
    F, H, Q, R = matrices(p, omega_rad_s)
    P_pred = linalg.solve_discrete_are(F.T, H.T, Q, R)
    K = (P_pred @ H.T / (H @ P_pred @ H.T + R)).ravel()
    A = (np.eye(3) - np.outer(K, H)) @ F
    return P_pred, K, A


def follow_limit_1_s(A, dt: float) -> float:
    """Decay rate [1/s] of the filter's oscillator poles: the poles of A other than the bias's
    (the one whose eigenvector lies most along c)."""
    ev, vec = np.linalg.eig(A)
    bias = int(np.argmax(np.abs(vec[2]) / np.linalg.norm(vec, axis=0)))
    rates = -np.log(np.abs(np.delete(ev, bias))) / dt
    return float(np.min(rates))


def response(p: Observer, freq_hz: float, decay_1_s: float, pred_time_s: float = 0.0) -> dict:
    """Forced response of the observer, frozen at the swing's own frequency, to a swing of
    `freq_hz` decaying as exp(-decay_1_s t). Returns gain (|G|), phase_deg (arg G; > 0 leads),
    follow_limit_1_s (the decay rate of its oscillator poles: the fastest swing decay it can
    follow) and follows (decay_1_s below that limit; else gain and phase are not what the
    filter puts out).
    """
    omega = 2.0 * np.pi * float(freq_hz)
    _, K, A = steady_state(p, omega)
    dt = float(p.dt_s)
    lam = np.exp((-float(decay_1_s) + 1j * omega) * dt)
    C = np.array([1.0, float(pred_time_s), 1.0])
    G = C @ np.linalg.solve(np.eye(3) - A / lam, K)
    limit = follow_limit_1_s(A, dt)
    return {"gain": float(abs(G)), "phase_deg": float(np.degrees(np.angle(G))),
            "follow_limit_1_s": limit, "follows": bool(float(decay_1_s) < limit)}


def settle_time_s(p: Observer, omega_rad_s: float, max_s: float = 600.0, tol: float = 0.1) -> float:
    """Time [s] after which the Kalman gain from P0 = p0 I stays within `tol` (relative, per
    component of the d, d_dot gains) of its steady state; inf if not within `max_s`."""
    F, H, Q, R = matrices(p, omega_rad_s)
    _, K_ss, _ = steady_state(p, omega_rad_s)
    Pk = float(p.p0) * np.eye(3)
    last_out = 0
    n = int(round(max_s / float(p.dt_s)))
    for k in range(1, n + 1):
        Pm = F @ Pk @ F.T + Q
        K = (Pm @ H.T / (H @ Pm @ H.T + R)).ravel()
        Pk = (np.eye(3) - np.outer(K, H)) @ Pm
        err = np.abs(K[:2] - K_ss[:2])
        if np.any(err > tol * np.abs(K_ss[:2])):
            last_out = k
        elif np.all(err < 1e-6 * np.abs(K_ss[:2])):
            break  # at the steady state to rounding: the recursion stays there
    return float("inf") if last_out == n else last_out * float(p.dt_s)
