"""Payload mass from hover thrust (swingjax/sim/mass_estimate.py) and the gain schedule (damper.py).

References are analytic: a level or tilted vehicle at rest gives m = (K_scale u + K_offset) cos(tilt) - m_Q;
the filter updates once per swing period with a = T_p / (T_p + tau).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.sim import damper, frames
from swingjax.sim import mass_estimate
from swingjax.sim.params import Damper, ParamError, SimParams, replace, with_values

G = 9.7985
M_Q = 1.4
K_SCALE, K_OFFSET = 5.33, -0.07
DT = 0.01
PERIOD_S = 2.0
OMEGA = 2.0 * math.pi / PERIOD_S
DAMP = Damper()


def _hover_series(n, throttle, tilt_rad=0.0, a_up_m_s2=0.0):
    """A vehicle tilted in roll, accelerating up at a_up: IMU specific force, attitude, throttle."""
    q = np.asarray(frames.quat_from_euler(tilt_rad, 0.0, 0.0))
    r = np.asarray(frames.quat_to_matrix(jnp.asarray(q)))
    f_body = r.T @ np.array([0.0, 0.0, -(G + a_up_m_s2)])
    return (np.full(n, throttle, np.float32), np.tile(f_body, (n, 1)).astype(np.float32),
            np.tile(q, (n, 1)).astype(np.float32))


def _expected(throttle, tilt_rad=0.0):
    return (K_SCALE * throttle + K_OFFSET) * math.cos(tilt_rad) - M_Q


def _replay(u, acc, q, age=0.0, omega=OMEGA, p=DAMP):
    m, present = mass_estimate.replay(u, age, acc, q, omega, K_SCALE, K_OFFSET, M_Q, G, p, DT)
    return np.asarray(m), np.asarray(present)


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0])
def test_steady_state_is_thrust_minus_vehicle_mass(tilt_deg):
    u, acc, q = _hover_series(700, 0.35, math.radians(tilt_deg))
    m, present = _replay(u, acc, q)
    want = _expected(0.35, math.radians(tilt_deg))
    assert abs(want - 0.3) < 0.1  # the numbers put a payload of ~0.3 kg under the vehicle
    assert np.all(m[:199] == 0.0) and not present[:199].any()  # nothing before the first full period
    np.testing.assert_allclose(m[200:], want, rtol=0, atol=2e-5)
    assert present[200:].all()


def test_filter_lag_is_first_order_per_period():
    tau = 3.0
    p = replace(DAMP, mest_tau_s=tau)
    n_per = int(PERIOD_S / DT)
    u0, u1 = 0.30, 0.36
    u, acc, q = _hover_series(10 * n_per, u0)
    u[2 * n_per:] = u1  # a step on a period boundary
    m, _ = _replay(u, acc, q, p=p)
    m0, m1 = _expected(u0), _expected(u1)
    alpha = PERIOD_S / (PERIOD_S + tau)
    for k in range(1, 8):
        got = m[(2 + k) * n_per - 1 + 1]  # just after the k-th period past the step ended
        want = m1 + (m0 - m1) * (1.0 - alpha) ** k
        assert got == pytest.approx(want, abs=2e-4), k
    # held flat in between: the estimate moves only at period ends
    assert np.all(m[3 * n_per + 1:4 * n_per - 1] == m[3 * n_per + 1])


def test_swing_vertical_force_averages_out_over_a_period():
    n = 1000
    u, acc, q = _hover_series(n, 0.35)
    t = np.arange(n) * DT
    # The cable tension's ripple at omega and 2 omega, 1 N of pull on the vehicle (1/m_Q in f_IMU).
    ripple_n = 1.0 * np.sin(OMEGA * t + 0.3) + 1.0 * np.sin(2.0 * OMEGA * t + 1.1)
    acc = acc.copy()
    acc[:, 2] += (ripple_n / M_Q).astype(np.float32)
    m, _ = _replay(u, acc, q)
    np.testing.assert_allclose(m[200:], _expected(0.35), atol=2e-3)
    # Over a window that is not the swing period the same ripple would leave a bias.
    off = np.mean(ripple_n[:150]) / G
    assert abs(off) > 5e-3


def _gate_case(kind):
    n = 2400
    u, acc, q = _hover_series(n, 0.35)
    age = np.zeros(n, np.float32)
    bad = slice(400, n)
    u[bad] = 0.40  # would move the estimate if the samples were used
    if kind == "nan_throttle":
        u[bad] = np.nan
    elif kind == "inf_accel":
        acc[bad, 2] = np.inf
    elif kind == "stale":
        age[bad] = 0.5
    elif kind == "low_throttle":
        u[bad] = 0.1
    elif kind == "tilt":
        _, acc_t, q_t = _hover_series(n, 0.40, math.radians(30.0))
        acc[bad], q[bad] = acc_t[bad], q_t[bad]
    elif kind == "climb":
        _, acc_c, _ = _hover_series(n, 0.40, a_up_m_s2=1.0)
        acc[bad] = acc_c[bad]
    return u, acc, q, age


@pytest.mark.parametrize("kind", ["nan_throttle", "inf_accel", "stale", "low_throttle", "tilt", "climb"])
def test_gates_hold_the_last_good_estimate(kind):
    u, acc, q, age = _gate_case(kind)
    m, present = _replay(u, acc, q, age=age)
    held = m[399]
    assert held == pytest.approx(_expected(0.35), abs=2e-5)
    assert np.all(m[400:] == held) and present[400:].all()
    assert np.all(np.isfinite(m))


def test_gates_open_again_and_the_estimate_moves():
    """The control for the gate test: the same throttle step with good samples moves the estimate."""
    u, acc, q, age = _gate_case("none")
    m, _ = _replay(u, acc, q, age=age)
    assert m[-1] == pytest.approx(_expected(0.40), abs=5e-3)


def test_payload_resting_on_the_ground_is_not_lifted():
    hover_empty = (M_Q - K_OFFSET) / K_SCALE  # the throttle that holds the vehicle alone
    u, acc, q = _hover_series(600, hover_empty)
    m, present = _replay(u, acc, q)
    assert abs(m[-1]) < 1e-3 and not present.any()


def test_scheduled_gain_holds_g_target_and_never_exceeds_kc_max():
    p = replace(DAMP, kc_mode=1.0, g_target=0.34, kc_min=0.02, kc_max=0.6, kc=0.128)
    m = jnp.array([0.134, 0.378, 0.756, 0.0, -1.0, 1e-9, np.inf, np.nan, 50.0], jnp.float32)
    kc = np.asarray(damper.scheduled_kc_target(m, True, p, M_Q, G))
    np.testing.assert_allclose(kc[:3], 0.34 * M_Q / (np.array([0.134, 0.378, 0.756]) * G), rtol=1e-6)
    assert np.all(kc <= 0.6) and np.all(kc >= 0.02)
    assert kc[3] == kc[4] == kc[5] == pytest.approx(0.6)  # no mass -> clipped, never larger
    assert kc[7] == pytest.approx(0.128)  # a non-finite estimate falls back to the fixed kc
    assert kc[8] == pytest.approx(0.02)
    # without a detected payload: the configured kc, clipped
    assert float(damper.scheduled_kc_target(0.378, False, p, M_Q, G)) == pytest.approx(0.128)


def test_rate_limit_and_first_step():
    p = replace(DAMP, kc_mode=1.0, kc_rate=0.1, kc_max=0.6, kc=0.128)
    s = damper.init()
    s = damper.schedule_step(s, 0.378, False, 0.378, False, False, p, M_Q, G, DT)
    assert float(s.kc) == pytest.approx(0.128)  # starts at its target, no ramp from NaN
    ks = []
    for _ in range(300):
        s = damper.schedule_step(s, 0.134, True, 0.134, True, True, p, M_Q, G, DT)
        ks.append(float(s.kc))
    ks = np.array(ks)
    assert np.max(np.diff(np.r_[0.128, ks])) <= 0.1 * DT + 1e-6
    assert ks[49] == pytest.approx(0.128 + 50 * 0.1 * DT, abs=1e-5)
    assert ks[-1] == pytest.approx(0.34 * M_Q / (0.134 * G), abs=1e-5)
    # the kc in use is the schedule's only in kc_mode 1
    assert float(damper.gain(s, p)) == pytest.approx(ks[-1])
    assert float(damper.gain(s, replace(p, kc_mode=0.0))) == pytest.approx(0.128)


def _schedule(u, p, acc, q):
    """The estimator and the schedule over a throttle series: (m_est, kc, settled) per sample."""
    def body(carry, x):
        mest, dmp = carry
        ui, ai, qi = x
        mest = mass_estimate.step(mest, ui, 0.0, ai, qi, OMEGA, K_SCALE, K_OFFSET, M_Q, G, p, DT)
        dmp = damper.schedule_step(dmp, mest.m_est_kg, mass_estimate.present(mest, p), *mass_estimate.heavier(mest, p),
                                   mass_estimate.settled(mest, p), p, M_Q, G, DT)
        return (mest, dmp), (mest.m_est_kg, dmp.kc, mass_estimate.settled(mest, p))
    return jax.lax.scan(body, (mass_estimate.init(), damper.init()), (u, acc, q))[1]


@pytest.fixture(scope="module")
def payload_change():
    """30 s of hover at 100 Hz, the payload changing at 12.5 s (mid-period: the period holding the
    change reads a mass between the two); returns run(m_before, m_after, p) -> numpy outputs."""
    run = jax.jit(_schedule)
    n, k = 3000, 1250

    def change(m0, m1, p):
        u, acc, q = _hover_series(n, 0.0)
        u[:k] = (m0 + M_Q - K_OFFSET) / K_SCALE
        u[k:] = (m1 + M_Q - K_OFFSET) / K_SCALE
        return tuple(np.asarray(a) for a in run(jnp.asarray(u), p, jnp.asarray(acc), jnp.asarray(q)))
    return change, k


SCHED = replace(DAMP, kc_mode=1.0, kc=0.128, g_target=0.34, kc_min=0.0, kc_max=0.6, kc_rate=0.1)


def _kc_of(m):
    return 0.34 * M_Q / (m * G)


def test_gain_does_not_rise_while_the_estimate_moves_after_a_drop(payload_change):
    """0.378 kg dropped: the 2 s filter walks the estimate through light masses (target up to
    kc_max); the gain holds until the estimate has settled, then goes to the fallback kc. The
    same with mest_settle_n 0 (rises allowed at any time) spikes: the test can fail."""
    change, k = payload_change
    m, kc, settled = change(0.378, 0.0, SCHED)
    before = kc[k - 1]
    assert before == pytest.approx(_kc_of(0.378), abs=1e-4) and settled[k - 1]
    walk = (m[k:] > 0.01) & (m[k:] < 0.3)
    assert walk.sum() > 200 and not settled[k:][walk].any()   # light masses, never settled
    assert kc[k:].max() <= before + 1e-6                        # no rise while it moves
    assert kc[-1] == pytest.approx(0.128, abs=1e-6)            # the fallback once no payload is seen
    _, kc_free, _ = change(0.378, 0.0, replace(SCHED, mest_settle_n=0.0))
    assert kc_free[k:].max() > 2.0 * before


def test_gain_falls_promptly_after_a_pick_up(payload_change):
    """0.756 kg picked up by an empty vehicle: the gain falls to the heavy payload's target one
    full period after the change (from the period's mass, before the filtered estimate is
    there) and never rises on the way, though the estimate passes through light masses."""
    change, k = payload_change
    m, kc, settled = change(0.0, 0.756, SCHED)
    want = _kc_of(0.756)
    n_per = int(PERIOD_S / DT)
    first_full = (k // n_per + 2) * n_per                        # end of the first whole period after k
    at = first_full + int((0.128 - want) / 0.1 / DT) + 2         # plus the ramp at kc_rate
    assert kc[at] == pytest.approx(want, abs=1e-3)
    assert m[at] < 0.9 * 0.756                                   # the estimate is not there yet
    assert kc[k:].max() <= 0.128 + 1e-6 and kc[-1] == pytest.approx(want, rel=0.01)
    # the tuned mass picked up: the estimate passes 0.1-0.3 kg (targets 0.16-0.49), the gain stays
    # within 2 % of the tuned mass's target (it rises to the settled estimate's, 0.4 % short here)
    m, kc, _ = change(0.0, 0.378, SCHED)
    assert ((m[k:] > 0.1) & (m[k:] < 0.3)).any()
    assert kc[k:].max() <= 1.02 * _kc_of(0.378)
    _, kc_free, _ = change(0.0, 0.378, replace(SCHED, mest_settle_n=0.0))
    assert kc_free[k:].max() > 1.25 * _kc_of(0.378)


def test_kc_min_above_kc_max_is_refused():
    with pytest.raises(ParamError, match="kc_min"):
        with_values(SimParams(), {"damper.kc_min": 0.5, "damper.kc_max": 0.4})


@pytest.mark.slow
def test_rollout_fixed_mode_ignores_the_schedule_and_scheduled_mode_follows_the_mass(compiled_rollout):
    base = with_values(SimParams(), {"damper.kc": 0.1, "flight.corr_mode": 2.0, "scenario.control_on_s": 1.0,
                                          "scenario.kick_force_n": 0.0, "scenario.duration_s": 8.0})
    other = replace(base, damper=replace(base.damper, g_target=1.5, kc_min=0.3, kc_max=0.4, kc_rate=5.0,
                                             mest_tau_s=0.0, mest_lift_kg=0.0, mest_settle_n=0.0))
    sched = replace(base, damper=replace(base.damper, kc_mode=1.0))
    out = compiled_rollout([base, other, sched], jax.random.PRNGKey(0), 8.0)
    a, b, c = ({k: v[i] for k, v in out.items()} for i in range(3))
    for name in a:  # everything but the estimate itself (its own tau changed) is bit-identical
        if name != "mass_est_kg":
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a["mass_est_kg"], b["mass_est_kg"])  # the schedule did run
    assert np.all(a["kc"] == np.float32(0.1))
    # kc_mode 1: the gain is the fallback until the estimate has settled, then G* m_Q / (m_L g) within +-10% of truth
    kc = c["kc"]
    assert np.all(kc <= base.damper.kc_max) and kc[0] == pytest.approx(0.1)
    m_end = c["mass_est_kg"][-1]
    assert m_end == pytest.approx(base.payload.mass_kg, rel=0.1)
    assert kc[-1] == pytest.approx(0.34 * 1.4 / (m_end * base.observer.g_m_s2), rel=0.05)
