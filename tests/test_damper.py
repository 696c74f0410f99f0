"""Tests of swingjax/sim/damper.py: signs, clipping, k_c = 0, the authors' fade, the correction
quaternion against scipy and the feed-forward acceleration of the Lua-applet variant."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from swingjax.sim import damper as dm
from swingjax.sim import params

M_Q = 1.4
DT = 0.01


@pytest.fixture(scope="module")
def step_j():
    return jax.jit(dm.step)


@pytest.fixture(scope="module")
def fade_trace():
    """jit(scan) of the damper over an amplitude trace (n, 2) at a constant force of 1 N."""
    def run(amp, p):
        def body(s, a):
            s, (dphi, dtheta) = dm.step(s, jnp.ones(2), a, 1.0, p, M_Q, DT)
            return s, (s.fade_gain, dphi, dtheta)
        return jax.lax.scan(body, dm.init(), amp)[1]
    return jax.jit(run)


def test_signs_follow_frd_and_the_paper():
    # payload forward (F_x > 0) -> nose down (dtheta < 0); payload right (F_y > 0) -> right roll
    dphi, dtheta = dm.correction_angles(jnp.array([2.0, 0.0]), 0.3, 0.5, M_Q)
    assert float(dtheta) < 0 and float(dphi) == 0.0
    np.testing.assert_allclose(float(dtheta), -2.0 * 0.3 / M_Q, rtol=1e-6)
    dphi, dtheta = dm.correction_angles(jnp.array([0.0, 2.0]), 0.3, 0.5, M_Q)
    assert float(dphi) > 0 and float(dtheta) == 0.0
    np.testing.assert_allclose(float(dphi), 2.0 * 0.3 / M_Q, rtol=1e-6)


def test_clipping():
    f = jnp.array([[100.0, -100.0], [-100.0, 100.0], [0.7, 0.7]])
    dphi, dtheta = dm.correction_angles(f, 0.3, 0.5, M_Q)
    np.testing.assert_allclose(dphi, [-0.5, 0.5, 0.7 * 0.3 / M_Q], rtol=1e-6)
    np.testing.assert_allclose(dtheta, [-0.5, 0.5, -0.7 * 0.3 / M_Q], rtol=1e-6)


def test_zero_gain_or_off_gives_exactly_zero(step_j):
    s = dm.init()
    for kc, enabled, force in [(0.0, 1.0, [3.0, -2.0]), (0.0, 1.0, [np.nan, np.inf]),
                               (0.3, 0.0, [3.0, -2.0])]:
        p = params.replace(params.Damper(), kc=kc)
        _, (dphi, dtheta) = step_j(s, jnp.array(force), jnp.array([5.0, 5.0]), enabled, p, M_Q, DT)
        for v in (float(dphi), float(dtheta)):
            assert v == 0.0 and not np.signbit(v)
    # and the same compiled function gives a non-zero output when on
    _, (dphi, dtheta) = step_j(s, jnp.array([3.0, -2.0]), jnp.array([5.0, 5.0]), 1.0,
                               params.replace(params.Damper(), kc=0.3), M_Q, DT)
    assert float(dtheta) < 0 and float(dphi) < 0
    assert step_j._cache_size() == 1


def test_fade_timing_follows_the_authors_logic(fade_trace):
    p = params.replace(params.Damper(), kc=0.3)
    n_hi, n_lo, n_back = 100, 500, 100            # 1 s swing, 5 s quiet, 1 s swing again
    amp = np.concatenate([np.full(n_hi, 2.0), np.full(n_lo, 0.5), np.full(n_back, 2.0)])
    amp = np.stack([amp, np.full_like(amp, 2.0)], axis=1).astype(np.float32)  # Y keeps swinging
    gain, dphi, dtheta = map(np.asarray, fade_trace(jnp.asarray(amp), p))
    gx = gain[:, 0].astype(np.float64)
    # the gain starts at 1 and the correction is there from the first step
    assert np.all(gx[:n_hi] == 1.0) and abs(dtheta[0] + 0.3 / M_Q) < 1e-6
    # below FADE_TH nothing happens for FADE_DLY = 2 s (timer > 2 s first at the 200th or,
    # with float32 summation of dt, the 201st quiet sample) ...
    first = n_hi + np.argmax(gx[n_hi:] < 1.0)
    assert first - n_hi + 1 in (200, 201), first - n_hi + 1
    # ... then a first-order decay with FADE_OUT_T = 1 s: g_k = (tau / (tau + dt))^k
    k = np.arange(1, n_hi + n_lo - first + 1)
    np.testing.assert_allclose(gx[first:n_hi + n_lo], (1.0 / (1.0 + DT)) ** k, rtol=1e-4)
    # after 1 s of fading the output is at ~e^-1 of its full value (pitch from the X gain)
    np.testing.assert_allclose(dtheta[first + 99] / dtheta[0], (1 / 1.01) ** 100, rtol=1e-4)
    # back above FADE_TH: timer reset, fast return with FADE_IN_T = 0.1 s
    g0 = gx[n_hi + n_lo - 1]
    k = np.arange(1, n_back + 1)
    expect = 1.0 - (1.0 - g0) * (0.1 / (0.1 + DT)) ** k
    np.testing.assert_allclose(gx[n_hi + n_lo:], expect, rtol=1e-4)
    # the Y axis never faded: roll correction stays at full value
    assert np.all(gain[:, 1] == 1.0)
    np.testing.assert_allclose(dphi, 0.3 / M_Q, rtol=1e-6)


def test_correction_quaternion_matches_scipy_zyx():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-0.5, 0.5, (20, 2))
    q = np.asarray(dm.correction_quaternion(jnp.asarray(ang[:, 0]), jnp.asarray(ang[:, 1])))
    for (dphi, dtheta), qi in zip(ang, q):
        # ZYX intrinsic: yaw first, then pitch, then roll -> angles given as [yaw, pitch, roll]
        x, y, z, w = Rotation.from_euler("ZYX", [0.0, dtheta, dphi]).as_quat()
        ref = np.array([w, x, y, z])
        ref = ref if ref[0] >= 0 else -ref
        np.testing.assert_allclose(qi, ref, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(qi), 1.0, atol=1e-6)


def test_accel_offset_signs_and_yaw_rotation():
    g = 9.80665
    th = 0.1
    # yaw 0 (nose North): nose-down -> North, right roll -> East
    a = np.asarray(dm.accel_offset_ne(0.0, -th, 0.0, g))
    np.testing.assert_allclose(a, [g * np.tan(th), 0.0], atol=1e-6)
    a = np.asarray(dm.accel_offset_ne(th, 0.0, 0.0, g))
    np.testing.assert_allclose(a, [0.0, g * np.tan(th)], atol=1e-6)
    # yaw 90 deg (nose East): forward is East, right is South
    a = np.asarray(dm.accel_offset_ne(0.0, -th, np.pi / 2, g))
    np.testing.assert_allclose(a, [0.0, g * np.tan(th)], atol=1e-5)
    a = np.asarray(dm.accel_offset_ne(th, 0.0, np.pi / 2, g))
    np.testing.assert_allclose(a, [-g * np.tan(th), 0.0], atol=1e-5)
    # general yaw: the NE vector is the body vector rotated by yaw (length kept)
    a = np.asarray(dm.accel_offset_ne(0.2, -0.1, 0.7, g))
    body = np.array([g * np.tan(0.1), g * np.tan(0.2)])
    c, s = np.cos(0.7), np.sin(0.7)
    np.testing.assert_allclose(a, [c * body[0] - s * body[1], s * body[0] + c * body[1]], rtol=1e-5)
