"""A planar linear model of the lean feedback loop: why the follow correction has one boundary G.

An independent reference for what the MJX model shows (studies/lean_feedback): small angles, one
horizontal axis, ArduPilot's loops reduced to their linear parts, the measured force fed to the
damper. `system_matrix(G)`, `growth_1_s`, `critical_gain`, `modes`, `growing_mode_hz`; the
defaults are the simulator's (SimParams()). The equations: docs/models.md, "analysis/lean_loop.py".
"""

from __future__ import annotations

import numpy as np

from swingjax.sim.params import GRAVITY_M_S2, SimParams

_DEFAULTS = SimParams()  # the simulator's defaults, from the one place that holds them
_FLIGHT = _DEFAULTS.flight


def system_matrix(G, input_tc_s=_FLIGHT.input_tc_s, m_vehicle_kg=_DEFAULTS.airframe.mass_kg,
                  m_payload_kg=_DEFAULTS.payload.mass_kg,
                  length_m=_DEFAULTS.payload.cable_length_m + _DEFAULTS.airframe.hook_below_cg_m,
                  pos_p=_FLIGHT.pos_p, vel_p=_FLIGHT.vel_p, vel_d=_FLIGHT.vel_d,
                  vel_filt_e_hz=_FLIGHT.vel_filt_e_hz, vel_filt_d_hz=_FLIGHT.vel_filt_d_hz) -> np.ndarray:
    """A (8x8) of d/dt [x, x', alpha, alpha', l, l', e_f, d_f] = A [...]. length_m: hook to payload."""
    g, M, m, L, tc = GRAVITY_M_S2, float(m_vehicle_kg), float(m_payload_kg), float(length_m), float(input_tc_s)
    e = np.eye(8)
    X, XD, A, AD, LN, LD, EF, DF = range(8)
    tau_e, tau_d = 1.0 / (2.0 * np.pi * float(vel_filt_e_hz)), 1.0 / (2.0 * np.pi * float(vel_filt_d_hz))
    x_dd = (M + m) * g / M * e[LN] + m * g / M * e[A]
    err = -float(pos_p) * e[X] - e[XD]
    ef_dot = (err - e[EF]) / tau_e
    df_dot = (ef_dot - e[DF]) / tau_d
    l_cmd = (float(vel_p) * e[EF] + float(vel_d) * e[DF]) / g + G * (e[A] + e[LN])
    l_dd = (l_cmd - e[LN] - tc * e[LD]) / tc ** 2
    return np.stack([e[XD], x_dd, e[AD], -(g * e[A] + x_dd) / L, e[LD], l_dd, ef_dot, df_dot])


def growth_1_s(G, **kw) -> float:
    """Largest real part of the eigenvalues [1/s]: > 0 means a mode grows."""
    return float(np.max(np.linalg.eigvals(system_matrix(G, **kw)).real))


def critical_gain(g_max=5.0, **kw) -> float:
    """The smallest G at which a mode grows (bisection; 0 if one grows at G = 0, nan if none
    does up to g_max)."""
    tol = 1e-9  # 1/s: a mode on the imaginary axis within rounding is not growing
    if growth_1_s(0.0, **kw) > tol:
        return 0.0
    if growth_1_s(g_max, **kw) <= tol:
        return float("nan")
    lo, hi = 0.0, float(g_max)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if growth_1_s(mid, **kw) > tol else (mid, hi)
    return hi


def modes(G, **kw) -> list[tuple[float, float]]:
    """(frequency [Hz], decay rate [1/s]) of the oscillatory modes, slowest first."""
    ev = np.linalg.eigvals(system_matrix(G, **kw))
    ev = sorted(ev[ev.imag > 1e-9], key=lambda z: z.imag)
    return [(float(z.imag / (2.0 * np.pi)), float(-z.real)) for z in ev]


def growing_mode_hz(G, **kw) -> float:
    """Frequency [Hz] of the mode with the largest real part."""
    ev = np.linalg.eigvals(system_matrix(G, **kw))
    return float(abs(ev[np.argmax(ev.real)].imag) / (2.0 * np.pi))
