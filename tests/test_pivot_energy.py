"""metrics.pivot_energy, the one pivot-frame energy computation of simulated and real swings:
the simulator's central differences unchanged, the smoothing a 50 Hz MoCap trace needs checked
on a synthetic swing with known derivatives, frame independence, and the valid mask."""

import numpy as np
import pytest

import mocap_writer
from swingjax.analysis import metrics
from swingjax.sim.frames import ned_to_mocap
from swingjax.sim.params import GRAVITY_M_S2

G = GRAVITY_M_S2


def _random_trace(n=1500, dt=0.01, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    veh = np.stack([0.05 * np.sin(3 * t + 0.3), 0.02 * np.cos(2 * t), -1 + 0.01 * np.sin(5 * t)], -1)
    veh = veh + 1e-4 * rng.standard_normal((n, 3))
    pay = veh + np.stack([0.5 * np.sin(3.1 * t) * np.exp(-t / 6), 0.2 * np.cos(3.1 * t),
                          1.0 - 0.1 * np.sin(3.1 * t) ** 2], -1)
    return veh, pay


def test_central_differences_are_evaluate_energy_figures_formula():
    # The formula evaluate.energy_figures had before it called pivot_energy, in float64.
    dt, L, start, n_win = 0.01, 1.09, 300, 1000
    veh, pay = _random_trace(dt=dt)
    r = pay - veh
    r_dot = (r[2:] - r[:-2]) / (2 * dt)
    a = (veh[2:] - 2 * veh[1:-1] + veh[:-2]) / dt ** 2
    power = -np.sum(a * r_dot, axis=1)
    energy = 0.5 * np.sum(r_dot ** 2, axis=1) + G * (L - r[1:-1, 2])
    idx = np.arange(1, len(veh) - 1)
    w = (idx >= start) & (idx < start + n_win - 1)
    ref = -power[w].sum() / (2 * energy[w].sum())
    k = np.arange(len(veh))
    out = metrics.pivot_energy(veh, pay, dt, L, (k >= start) & (k < start + n_win - 1),
                               down=(0.0, 0.0, 1.0), half_width=1)
    assert float(out["pivot_damping_1_s"]) == pytest.approx(ref, rel=1e-4)
    assert int(out["n"]) == w.sum()


@pytest.mark.parametrize("m", [1, 2, 3, 5])
def test_derivative_weights_are_exact_on_polynomials(m):
    d1, d2 = metrics.derivative_weights(m)
    k = np.arange(-m, m + 1, dtype=float)
    deg = 2 if m == 1 else 3
    c = np.array([0.3, -1.2, 0.7, 0.25])[:deg + 1]      # p(k) = sum c_j k^j
    p = sum(cj * k ** j for j, cj in enumerate(c))
    assert d1 @ p == pytest.approx(c[1], abs=1e-12)     # p'(0)
    assert d2 @ p == pytest.approx(2 * c[2], abs=1e-12)  # p''(0)


def test_smoothing_at_50_hz_against_exact_derivatives():
    # A known swing (0.5 Hz, the vehicle at 0.12 of d_rel and -30 deg) sampled at 50 Hz with
    # 0.3 mm white noise on both markers (above what the published records show: vehicle
    # <= 0.06, payload <= 0.28 mm); the reference uses the analytic positions' derivatives.
    fl = mocap_writer.Flight()
    t, veh, pay = mocap_writer.sample(fl, noise_m=3e-4, seed=0)
    i0, n = 1050, 1000                      # 21-41 s: inside the first decay, off its kink
    r_dot, a_veh, r = fl.derivatives(t[i0:i0 + n])
    power = -np.sum(a_veh * r_dot, axis=1)
    energy = 0.5 * np.sum(r_dot ** 2, axis=1) + G * (fl.length_m + r[:, 1])
    exact = -power.sum() / (2 * energy.sum())
    errors = {}
    for m in (1, 3):
        idx = np.arange(i0 - m, i0 + n + m)
        w = (idx >= i0) & (idx < i0 + n)
        out = metrics.pivot_energy(veh[idx], pay[idx], t[1] - t[0], fl.length_m, w,
                                   down=(0.0, -1.0, 0.0), half_width=m)
        errors[m] = float(out["pivot_damping_1_s"]) / exact - 1.0
    assert abs(errors[3]) < 0.03
    assert abs(errors[1]) > 3 * abs(errors[3])   # why the MoCap figures smooth (+-0.06 s)


def test_same_figures_in_ned_and_mocap_axes():
    veh, pay = _random_trace()
    k = np.arange(len(veh))
    w = (k > 100) & (k < 1300)
    ned = metrics.pivot_energy(veh, pay, 0.01, 1.0, w, down=(0.0, 0.0, 1.0), half_width=3)
    moc = metrics.pivot_energy(ned_to_mocap(veh), ned_to_mocap(pay), 0.01, 1.0, w,
                               down=tuple(ned_to_mocap(np.array([0.0, 0.0, 1.0]))), half_width=3)
    for key in ("pivot_damping_1_s", "energy_damping_1_s", "pivot_share"):
        assert float(moc[key]) == pytest.approx(float(ned[key]), rel=1e-5)


def test_invalid_samples_leave_their_stencils_out():
    # NaN in a hole must not leak, and exactly the samples whose +-m stencil touches the hole
    # drop out: the result equals a float64 reference of the clean trace over those samples.
    veh, pay = _random_trace()
    n, m, dt, L = len(veh), 3, 0.01, 1.0
    k = np.arange(n)
    w = (k > 100) & (k < 1300)
    hole = (k >= 600) & (k < 610)
    pay_nan = np.where(~hole[:, None], pay, np.nan)
    out = metrics.pivot_energy(veh, pay_nan, dt, L, w, valid=~hole, half_width=m)

    d1, d2 = metrics.derivative_weights(m)
    def deriv(x, c):    # sum_j c_j x[k + j - m] at k = m .. n-m-1
        return np.stack([np.convolve(x[:, i], c[::-1], mode="valid") for i in range(3)], axis=1)
    r = pay - veh
    power = -np.sum(deriv(veh, d2) / dt ** 2 * deriv(r, d1) / dt, axis=1)
    energy = 0.5 * np.sum((deriv(r, d1) / dt) ** 2, axis=1) + G * (L - r[m:n - m, 2])
    kk = k[m:n - m]
    use = w[m:n - m] & ~((kk >= 600 - m) & (kk < 610 + m))
    assert int(out["n"]) == use.sum() == (w.sum() - hole.sum() - 2 * m)
    assert float(out["pivot_damping_1_s"]) == pytest.approx(-power[use].sum() / (2 * energy[use].sum()), rel=2e-4)
    assert all(np.isfinite(float(v)) for v in out.values())
