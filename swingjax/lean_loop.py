"""A planar linear model of the lean feedback loop: why the follow correction has one boundary G.

An independent reference for what the MJX model shows (studies/lean_feedback): small angles, one
horizontal axis, the vehicle's attitude response reduced to a first-order lag. States
x, x_dot (vehicle), alpha, alpha_dot (cable from the vertical, payload ahead > 0), l (lean,
forward > 0):

    M x''       = (M + m) g l + m g alpha        thrust carries both masses; the cable pulls
    L alpha''   = -g alpha - x''                 the pendulum on an accelerating pivot
    F           = m g (alpha + l)                the cable's pull along body x: what the IMU sees
    l_cmd       = -(k_p x + k_d x') / g + G (alpha + l)
    tau_a l'    = l_cmd - l

with G = k_c m g / M the lean feedback gain (evaluate.lean_feedback_gain) and the position hold
of AC_PosControl reduced to its P terms: accel = PSC_VELXY_P (PSC_POSXY_P (0 - x) - x'), i.e.
k_p = PSC_POSXY_P PSC_VELXY_P, k_d = PSC_VELXY_P (the velocity I and D terms, the target shaping
and the filters are left out). The force is the measured one (no estimator). The damper's
boundary is where an eigenvalue crosses into the right half plane; the mode that crosses is a
faster one than the swing, and the crossing G depends on the attitude lag, hardly on m_L.
"""

from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.80665
# ArduPilot Copter defaults (DESIGN.md, reference numbers): PSC_POSXY_P 1.0, PSC_VELXY_P 2.0.
K_P_DEFAULT = 1.0 * 2.0   # 1/s^2
K_D_DEFAULT = 2.0         # 1/s


def system_matrix(G, tau_a_s, m_vehicle_kg=1.4, m_payload_kg=0.378, length_m=1.09,
                  k_p=K_P_DEFAULT, k_d=K_D_DEFAULT) -> np.ndarray:
    """A (5x5) of d/dt [x, x', alpha, alpha', l] = A [...]. length_m: hook to payload."""
    g, M, m, L = GRAVITY_M_S2, float(m_vehicle_kg), float(m_payload_kg), float(length_m)
    e = np.eye(5)
    x_dd = np.array([0.0, 0.0, m * g / M, 0.0, (M + m) * g / M])
    l_cmd = np.array([-k_p / g, -k_d / g, G, 0.0, G])
    return np.stack([e[1], x_dd, e[3], -(g * e[2] + x_dd) / L, (l_cmd - e[4]) / float(tau_a_s)])


def growth_1_s(G, tau_a_s, **kw) -> float:
    """Largest real part of the eigenvalues [1/s]: > 0 means a mode grows."""
    return float(np.max(np.linalg.eigvals(system_matrix(G, tau_a_s, **kw)).real))


def critical_gain(tau_a_s, g_max=5.0, **kw) -> float:
    """The smallest G at which a mode grows (bisection; nan if stable up to g_max, 0 if at G = 0)."""
    if growth_1_s(0.0, tau_a_s, **kw) > 1e-9:
        return 0.0
    if growth_1_s(g_max, tau_a_s, **kw) <= 1e-9:
        return float("nan")
    lo, hi = 0.0, float(g_max)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if growth_1_s(mid, tau_a_s, **kw) > 1e-9 else (mid, hi)
    return hi


def mode_freqs_hz(G, tau_a_s, **kw) -> np.ndarray:
    """Frequencies [Hz] of the oscillatory modes, slowest first."""
    ev = np.linalg.eigvals(system_matrix(G, tau_a_s, **kw))
    return np.sort(ev.imag[ev.imag > 1e-9]) / (2.0 * np.pi)


def unstable_mode_hz(G, tau_a_s, **kw) -> float:
    """Frequency [Hz] of the mode with the largest real part."""
    ev = np.linalg.eigvals(system_matrix(G, tau_a_s, **kw))
    return float(abs(ev[np.argmax(ev.real)].imag) / (2.0 * np.pi))
