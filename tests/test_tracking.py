"""The observer's small-signal response to a decaying swing (swingjax/analysis/tracking.py), against the
float32 EKF of observer.py run on synthetic swings."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.sim import observer as ob
from swingjax.sim.params import SimParams, replace
from swingjax.analysis import tracking

DT = 0.01
F_HZ = 0.5
N = 3000  # 30 s


def observer_params(r_meas, q_d=1e-3, q_dd=1e-2, q_c=1e-4):
    """Frozen at the swing's frequency, no innovation clip (the small-signal regime)."""
    o = SimParams().observer
    return replace(o, r_meas=r_meas, q_d=q_d, q_dd=q_dd, q_c=q_c, freq_online=0.0,
                     w_init_rad_s=2 * np.pi * F_HZ, inn_max_n=100.0)


@pytest.fixture(scope="module")
def run():
    """jit(vmap(scan)) of the EKF over (B, N) X-axis inputs -> (B, N) force estimates d + c."""
    def one(z, p):
        def body(s, zk):
            s = ob.step(s, jnp.stack([zk, zk]), p)
            return s, ob.force_estimate(s, 0.0)[0]
        return jax.lax.scan(body, ob.init(p), z)[1]
    return jax.jit(jax.vmap(one))


def decaying_swing(sigma, amp=1.0):
    t = np.arange(1, N + 1) * DT
    lam_k = np.exp((-sigma + 2j * np.pi * F_HZ) * t)
    return t, lam_k, (amp * lam_k.imag).astype(np.float32)


def fitted_gain(est, lam_k, window):
    """G from est_k = Im(G lam^k) = Im G Re(lam^k) + Re G Im(lam^k), least squares over window."""
    basis = np.stack([lam_k.real, lam_k.imag], axis=1)[window]
    (im, re), *_ = np.linalg.lstsq(basis, est[window], rcond=None)
    return complex(re, im)


@pytest.mark.parametrize("r_meas", [46.0, 4.6, 1.0])
def test_an_undamped_swing_is_followed_exactly(r_meas):
    # The filter's model holds the undamped oscillator, so it has unit gain at the frequency of
    # its map (symplectic Euler turns by 2 asin(w dt / 2) per step, ~1e-4 above w dt here).
    w = 2 * np.pi * F_HZ
    f_map = 2 * np.arcsin(w * DT / 2) / (2 * np.pi * DT)
    g = tracking.response(observer_params(r_meas), F_HZ, 0.0)
    assert abs(g["gain"] - 1.0) < 1e-4            # at w itself: off by the map's frequency error
    _, K, A = tracking.steady_state(observer_params(r_meas), w)
    lam = np.exp(2j * np.pi * f_map * DT)
    G = np.array([1.0, 0.0, 1.0]) @ np.linalg.solve(np.eye(3) - A / lam, K)
    assert abs(G - 1.0) < 1e-9


def test_decaying_swing_response_matches_the_float32_ekf(run):
    cases = [(4.6, 0.15), (1.0, 0.4), (46.0, 0.05)]
    zs, lams = [], []
    for _, sigma in cases:
        _, lam_k, z = decaying_swing(sigma)
        zs.append(z)
        lams.append(lam_k)
    est = np.asarray(run(jnp.asarray(np.stack(zs)), jax.tree.map(
        lambda *v: jnp.asarray(v, jnp.float32), *[observer_params(r) for r, _ in cases])))
    window = slice(2000, 2800)  # 20-28 s: P settled, start-up transient gone, input still > 1e-5
    for (r, sigma), e, lam_k in zip(cases, est, lams):
        want = tracking.response(observer_params(r), F_HZ, sigma)
        assert want["follows"]
        got = fitted_gain(e.astype(np.float64), lam_k, window)
        assert abs(abs(got) / want["gain"] - 1.0) < 0.03, (r, sigma, abs(got), want)
        assert abs(np.degrees(np.angle(got)) - want["phase_deg"]) < 1.5, (r, sigma, got, want)


def test_a_swing_faster_than_the_follow_limit_is_overestimated_without_bound(run):
    # R_MEAS 46 with these Q: the oscillator poles decay at ~0.33 1/s. A swing damped to
    # tau = 1.6 s (the paper's k_c = 0.3 result) decays faster: the estimate outlives it.
    p = observer_params(46.0)
    sigma = 1.0 / 1.6
    g = tracking.response(p, F_HZ, sigma)
    assert not g["follows"] and 0.2 < g["follow_limit_1_s"] < sigma
    t, lam_k, z = decaying_swing(sigma, amp=5.0)
    est = np.asarray(run(jnp.asarray(z[None]), jax.tree.map(lambda v: jnp.asarray(v, jnp.float32)[None], p)))[0]
    env = lambda x, a, b: np.max(np.abs(x[(t >= a) & (t < b)]))
    ratio_early, ratio_late = env(est, 4, 6) / env(z, 4, 6), env(est, 14, 16) / env(z, 14, 16)
    assert ratio_late > 5.0 * ratio_early > 5.0, (ratio_early, ratio_late)
