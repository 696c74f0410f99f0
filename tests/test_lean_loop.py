"""The planar linear model of the lean feedback loop (swingjax/lean_loop.py): analytic limits and
the properties the MJX studies found (one boundary G across masses, lowered by attitude lag, and
a faster mode than the swing that crosses)."""

import numpy as np
import pytest

from swingjax import evaluate
from swingjax import lean_loop as LL


def test_without_position_hold_or_attitude_lag_the_swing_is_the_free_vehicle_pendulum():
    f = LL.mode_freqs_hz(0.0, 1e-4, k_p=0.0, k_d=0.0)
    want = float(evaluate.coupled_freq_hz(1.04, 0.05, 1.4, 0.378))
    assert len(f) == 1 and abs(f[0] / want - 1.0) < 1e-3, (f, want)


def test_the_passive_hold_is_stable_and_an_instant_attitude_response_tolerates_g_up_to_one():
    for tau in (0.05, 0.15, 0.3):
        assert LL.growth_1_s(0.0, tau) < 0.0
    # With l following its command at once, l = (G alpha - ...) / (1 - G): singular at G = 1.
    assert 0.97 < LL.critical_gain(0.005) <= 1.0
    assert 0.99 < LL.critical_gain(0.001) <= 1.0


def test_attitude_lag_lowers_the_boundary_and_the_mode_that_crosses_is_faster_than_the_swing():
    taus = [0.02, 0.05, 0.1, 0.15, 0.2]
    crit = [LL.critical_gain(t) for t in taus]
    assert all(a > b for a, b in zip(crit, crit[1:])), crit
    for t, gc in zip(taus, crit):
        swing = LL.mode_freqs_hz(0.0, t)[-1]      # the pendulum-like mode of the held vehicle
        assert LL.unstable_mode_hz(1.001 * gc, t) > 1.15 * swing


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.15])
def test_the_boundary_is_one_g_for_every_payload_mass(tau):
    crit = np.array([LL.critical_gain(tau, m_payload_kg=m) for m in (0.134, 0.25, 0.378, 0.471)])
    assert crit.max() / crit.min() < 1.2, crit
    # ... while the k_c that reaches it differs by about the mass ratio 0.471 / 0.134 = 3.5
    kc = crit * 1.4 / (np.array([0.134, 0.25, 0.378, 0.471]) * LL.GRAVITY_M_S2)
    assert kc.max() / kc.min() > 2.5
