"""Tests of the observer's robustness gates (swingjax/sim/observer.py, issue 9), each on a synthetic
signal where its effect is known, plus: all flags off is the paper's EKF bit for bit, and the
float32 gated observer agrees with the float64 reference (tests/reference_observer.py).

Compiles are kept few: one jit(vmap(scan)) per trace length (2500, 4000 and 8000 samples), batches
padded to a multiple of 4, one jitted single step.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reference_observer import ReferenceObserver
from swingjax.sim import observer as ob
from swingjax.sim import params

DT = 0.01
N = 2500                  # 25 s at 100 Hz, the trace length of most tests
F_HZ = 0.6
DROP = slice(1500, 1600)  # the 1 s window (15-16 s) of the dropout tests
DEFAULT = params.Observer()
ALL_GATES = dict(gate_energy=1.0, gate_amp=1.0, gate_nis=1.0, gate_nan=1.0, shared_w=1.0)
# The authors' flight-script Q (1e9 x the code defaults, research notes A.2): d, c track.
FLIGHT_Q = dict(q_d=9.5367432e-3, q_dd=2.3841858e-3, q_c=4.7683716e-3)


def obs(**changes):
    return params.replace(DEFAULT, **changes)


def stack(ps):
    return jax.tree_util.tree_map(lambda *v: jnp.asarray(v, jnp.float32), *ps)


def swing(n=N, f_hz=F_HZ, amp=3.0, bias=0.5, sd=0.3, seed=0):
    """(n, 2) z: X = amp sin(w t) + bias, Y = the same with phase +1 rad, plus white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1) * DT
    w = 2 * np.pi * f_hz
    clean = np.stack([np.sin(w * t), np.sin(w * t + 1.0)], axis=1) * amp + bias
    return (clean + rng.normal(0.0, sd, (n, 2))).astype(np.float32)


def amp_of(x):
    return np.hypot(x[..., 0], x[..., 1] / x[..., 3])


@pytest.fixture(scope="module")
def run():
    """(list of z (n, 2), list of Observer) -> dict of numpy traces, each (B, n, ...)."""
    def one(zs, p):
        def body(s, z):
            s = ob.step(s, z, p)
            leaves = [s.P] + jax.tree_util.tree_leaves(s.gate)
            finite = jnp.stack([jnp.isfinite(v).all() for v in leaves]).all()
            return s, dict(x=s.x, P=s.P, hold=s.hold, trusted=s.gate.trusted, power=s.gate.power, finite=finite)
        return jax.lax.scan(body, ob.init(p), zs)[1]
    batched = jax.jit(jax.vmap(one))

    def call(zs, ps):
        pad = -len(zs) % 4
        out = batched(jnp.asarray(np.stack(list(zs) + [zs[0]] * pad)), stack(list(ps) + [ps[0]] * pad))
        return {k: np.asarray(v)[:len(zs)] for k, v in out.items()}
    return call


@pytest.fixture(scope="module")
def step_j():
    return jax.jit(ob.step)


@pytest.fixture(scope="module")
def swung_state():
    """The state after 15 s of a noisy swing, gates off."""
    def body(s, z):
        return ob.step(s, z, DEFAULT), None
    return jax.jit(lambda zs: jax.lax.scan(body, ob.init(DEFAULT), zs)[0])(jnp.asarray(swing(n=1500, sd=1.0, seed=7)))


def test_flags_off_is_the_papers_ekf_bit_for_bit(run):
    # The ungated path (public predict + update, the paper's EKF) against step with every flag
    # off, default and far-off thresholds alike: identical floats, not just close ones.
    z = swing(sd=1.5, seed=1)
    z[700, 0] += 100.0                                       # a spike the clip handles
    z[1800:, 1] = 0.02 * z[1800:, 1]                         # Y goes quiet: the freeze switches
    far = obs(f_hold_n=20.0, f_rej_n=0.0, nis_max=0.1, rb_nis=1.0, en_on_n=0.0, en_off_n=0.0,
              en_tau_s=0.1, en_fast_hz=3.0, en_slow_hz=0.1)
    frozen = obs(freq_online=0.0)

    def ungated(zs, p):
        def body(s, zk):
            s = ob.update(ob.predict(s, p), zk, p)
            return s, (s.x, s.P)
        return jax.lax.scan(body, ob.init(p), zs)[1]
    x_u, P_u = jax.jit(jax.vmap(ungated))(jnp.asarray(np.stack([z] * 4)), stack([DEFAULT, far, frozen, DEFAULT]))
    got = run([z, z, z], [DEFAULT, far, frozen])
    for i in range(3):
        assert np.array_equal(got["x"][i], np.asarray(x_u)[i]), i
        assert np.array_equal(got["P"][i], np.asarray(P_u)[i]), i
    # and the ungated path is still the paper's equations (float64 reference, as test_observer)
    err = np.abs(got["x"][0].astype(np.float64) - ReferenceObserver(DEFAULT).run(z)).max(axis=(0, 1))
    assert err[0] < 1e-3 and err[2] < 1e-3 and err[1] < 5e-3 and err[3] < 2e-4, err


def test_amplitude_hold_at_zero_crossings(run, step_j, swung_state):
    # A 1 N sinusoid without bias: |z| <= F_HOLD = 0.1 N for a fraction (2/pi) asin(0.1) = 6.4 %
    # of the time. There omega must not move at all; elsewhere it is updated.
    t = np.arange(1, N + 1) * DT
    z = np.stack([np.sin(2 * np.pi * F_HZ * t), np.sin(2 * np.pi * F_HZ * t + 1.0)], axis=1)
    z = (z + np.random.default_rng(5).normal(0.0, 0.02, z.shape)).astype(np.float32)
    got = run([z, z], [obs(gate_amp=1.0), DEFAULT])
    held = np.abs(z) <= DEFAULT.f_hold_n
    assert abs(held.mean() / (2 / np.pi * np.arcsin(0.1)) - 1) < 0.15, held.mean()
    dw_gated = np.diff(got["x"][0][..., 3], axis=0)            # (N-1, 2): step k-1 -> k
    dw_plain = np.diff(got["x"][1][..., 3], axis=0)
    assert np.all(dw_gated[held[1:]] == 0.0)
    assert np.all(got["hold"][0][held] == 1.0)
    assert (dw_plain[held[1:]] != 0.0).mean() > 0.9              # without the gate it moves there
    free = ~held[1:] & (got["hold"][0][1:] < 0.5)
    assert (dw_gated[free] != 0.0).mean() > 0.9
    # zero injection: every |z| <= F_HOLD is the same observation, z = 0
    p = obs(gate_amp=1.0)
    a, b, c = (step_j(swung_state, jnp.asarray(v, jnp.float32), p) for v in ([0.0, 0.0], [0.08, -0.05], [-0.1, 0.1]))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.x, c.x) and np.array_equal(a.P, b.P)
    u = step_j(swung_state, jnp.asarray([0.08, -0.05], jnp.float32), DEFAULT)
    assert not np.array_equal(np.asarray(u.x[:, :3]), np.asarray(a.x[:, :3]))


def _predicted(s, p, q_w):
    """float64 prediction of state s per axis: (x_pred (2, 4), P_pred (2, 4, 4)) with Q_W = q_w."""
    x = np.asarray(s.x, np.float64)
    P = np.asarray(s.P, np.float64)
    xs, Ps = [], []
    for a in range(2):
        d, dd, c, w = x[a]
        dd1 = dd - DT * w * w * d
        xs.append([d + DT * dd1, dd1, c, w])
        F = np.array([[1 - DT**2 * w**2, DT, 0, -2 * DT**2 * w * d], [-DT * w**2, 1, 0, -2 * DT * w * d],
                      [0, 0, 1, 0], [0, 0, 0, 1]])
        Ps.append(F @ P[a] @ F.T + np.diag([p.q_d, p.q_dd, p.q_c, q_w]))
    return np.array(xs), np.array(Ps)


def test_sensor_spike_rejected_or_deweighted(step_j, swung_state):
    s = swung_state
    assert np.all(np.asarray(s.hold) == 0.0)                   # omega is being estimated
    x_pred, P_pred = _predicted(s, DEFAULT, DEFAULT.q_w)
    y_pred = x_pred[:, 0] + x_pred[:, 2]
    normal_y = y_pred[1] + np.copysign(0.2, y_pred[1])          # |z_y| > F_HOLD: no hold on Y
    spike = jnp.asarray([y_pred[0] + 100.0, normal_y], jnp.float32)
    plain = step_j(s, spike, DEFAULT)
    # amplitude reject (|z| >= F_REJ): predict only, no Q_W, omega and P_ww exactly kept
    rej = step_j(s, spike, obs(gate_amp=1.0))
    _, P_noqw = _predicted(s, DEFAULT, 0.0)
    np.testing.assert_allclose(np.asarray(rej.x[0]), x_pred[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(rej.P[0]), P_noqw[0], rtol=1e-5, atol=1e-9)
    assert rej.x[0, 3] == s.x[0, 3] and rej.P[0, 3, 3] == s.P[0, 3, 3]
    # NIS reject (NIS = 100^2 / S >> NIS_MAX * RB_NIS = 12): predict only, Q_W added
    nis = step_j(s, spike, obs(gate_nis=1.0))
    np.testing.assert_allclose(np.asarray(nis.x[0]), x_pred[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(nis.P[0]), P_pred[0], rtol=1e-5, atol=1e-9)
    # the ungated EKF takes the (clipped) spike: d moves by K_d * INN_MAX
    assert abs(float(plain.x[0, 0]) - x_pred[0, 0]) > 0.5 * abs(float(rej.x[0, 0]) - x_pred[0, 0]) + 1e-4
    # Y saw a normal sample: the same with or without the gates
    for g in (rej, nis):
        assert np.array_equal(np.asarray(g.x[1]), np.asarray(plain.x[1]))
    # a moderate spike, NIS_MAX < NIS < NIS_MAX * RB_NIS: R scaled by NIS / NIS_MAX
    H = np.array([1.0, 0.0, 1.0, 0.0])
    S = H @ P_pred[0] @ H + DEFAULT.r_meas
    r = np.sqrt(8.0 * S)                                       # NIS = 8
    mid = step_j(s, jnp.asarray([y_pred[0] + r, normal_y], jnp.float32), obs(gate_nis=1.0))
    S_eff = H @ P_pred[0] @ H + DEFAULT.r_meas * 8.0 / DEFAULT.nis_max
    K_eff = P_pred[0] @ H / S_eff
    expect = x_pred[0] + K_eff * DEFAULT.inn_max_n
    np.testing.assert_allclose(np.asarray(mid.x[0], np.float64), expect, rtol=1e-4, atol=1e-6)
    mid_plain = step_j(s, jnp.asarray([y_pred[0] + r, normal_y], jnp.float32), DEFAULT)
    ratio = (float(mid.x[0, 0]) - x_pred[0, 0]) / (float(mid_plain.x[0, 0]) - x_pred[0, 0])
    assert abs(ratio - S / S_eff) < 1e-3 * S / S_eff, (ratio, S / S_eff)


def test_zero_dropout_keeps_omega_with_the_amplitude_hold(run):
    # The X sensor reads 0 for 1 s in the middle of a swing: with the hold, omega is kept exactly
    # (every sample is |z| <= F_HOLD); the ungated EKF chases the missing swing.
    z = swing(seed=3)
    z[DROP, 0] = 0.0
    got = run([z, z], [obs(gate_amp=1.0), DEFAULT])
    w = got["x"][..., 0, 3] / (2 * np.pi)                       # (2, N) X frequency [Hz]
    before = DROP.start - 1
    assert np.all(w[0, DROP] == w[0, before])
    assert np.abs(w[1, DROP] - w[1, before]).max() > 3e-3          # observed 0.011 Hz
    assert abs(w[0, -1] / F_HZ - 1) < 0.02


def test_stuck_axis_is_left_out_of_the_shared_frequency(run):
    # X sticks at +6 N or at -6 N for 1 s (both beyond any swing, so |innovation| > INN_MAX at
    # every sample). Sharing omega, X is left out: omega is then Y's alone, the same whatever X
    # reads, and the same on both axes. Independent axes: the stuck X drags its own omega.
    z = swing(seed=3)
    up, down = z.copy(), z.copy()
    up[DROP, 0], down[DROP, 0] = 6.0, -6.0
    got = run([up, down, up, down], [obs(shared_w=1.0)] * 2 + [DEFAULT] * 2)
    w = got["x"][..., 3]                                           # (4, N, 2)
    assert np.array_equal(w[0, :, 0], w[0, :, 1]) and np.array_equal(w[1, :, 0], w[1, :, 1])
    assert np.array_equal(w[0, DROP], w[1, DROP])
    assert np.abs(w[2, DROP, 0] - w[3, DROP, 0]).max() / (2 * np.pi) > 0.01   # observed 0.026 Hz


def test_nan_burst_guard_keeps_omega_and_recovers(run):
    z = swing(seed=3)
    bad = z.copy()
    bad[1500:1550, 0] = np.nan                                   # 0.5 s of NaN on X
    guard = obs(gate_nan=1.0, gate_energy=1.0)                   # the energy filters see the NaN too
    got = run([bad, z, bad, bad], [guard, guard, obs(gate_energy=1.0), DEFAULT])
    x = got["x"]
    assert np.isfinite(x[0]).all() and got["finite"][0].all()
    assert np.all(x[0, 1500:1550, 0, 3] == x[0, 1499, 0, 3])     # omega kept through the burst
    assert np.all(x[0, 1500:1550, 0, :3] == 0.0)                 # d, d_dot, c reset
    assert np.array_equal(x[0, :, 1], x[1, :, 1])                # Y never noticed
    # 9.5 s later the frequency is back (after a transient: omega's variance restarts at P0)
    assert abs(x[0, -1, 0, 3] / (2 * np.pi * F_HZ) - 1) < 0.02
    assert amp_of(x[0, -1, 0]) > 0.5 * 3.0
    # without the guard one NaN sample poisons the EKF for good; with only the energy gate the
    # NaN stays in the band filters, the gate closes and never reopens: zeros injected forever
    assert not np.isfinite(x[3, -1]).all()
    assert np.isnan(got["power"][2, -1, 0]) and np.all(got["trusted"][2, 1500:, 0] == 0.0)
    assert np.all(x[2, 1500:, 0, 3] == x[2, 1499, 0, 3])


def test_quiet_period_energy_gate_closes_and_freezes_omega(run):
    # 20 s of a 3 N swing, then 60 s of 0.5 N noise on the bias. The estimated amplitude decays
    # far too slowly for the amplitude freeze (the oscillator has no damping), so the ungated
    # omega keeps drifting on noise. The band power decays with the EMA, exp(-t / EN_TAU); the
    # gate closes when it reaches EN_OFF^2, i.e. EN_TAU ln(P_end / EN_OFF^2) after the swing,
    # and from then on omega does not move.
    n_swing, n = 2000, 8000
    z = swing(n=n, sd=0.5, seed=1)
    z[n_swing:] = (0.5 + np.random.default_rng(2).normal(0.0, 0.5, (n - n_swing, 2))).astype(np.float32)
    got = run([z, z], [obs(gate_energy=1.0), DEFAULT])
    trusted, power, w = got["trusted"][0, :, 0], got["power"][0, :, 0], got["x"][..., 0, 3]
    assert trusted[:100].max() == 1.0 and trusted[n_swing - 1] == 1.0   # opened within 1 s
    k_close = n_swing + int(np.argmax(trusted[n_swing:] < 0.5))
    assert trusted[k_close:].max() == 0.0                       # stays closed on noise
    expect_s = DEFAULT.en_tau_s * np.log(power[n_swing - 1] / DEFAULT.en_off_n**2)
    assert abs((k_close - n_swing) * DT / expect_s - 1) < 0.1, ((k_close - n_swing) * DT, expect_s)
    assert np.all(w[0, k_close:] == w[0, k_close])
    assert np.all(got["hold"][0, k_close:, 0] == 1.0)
    assert np.abs(w[1, k_close:] - w[1, k_close]).max() / (2 * np.pi) > 0.03   # observed 0.096 Hz


def test_shared_frequency_is_the_information_weighted_update(step_j, swung_state):
    # One step from a state where both axes carry the same omega: the shared omega is the
    # 1/P_ww-weighted mean of what each axis's own (ungated) update would give; an axis whose
    # innovation exceeds INN_MAX is left out.
    w_mean = float(jnp.mean(swung_state.x[:, 3]))
    s = ob.ObserverState(x=swung_state.x.at[:, 3].set(w_mean), P=swung_state.P, hold=swung_state.hold,
                         gate=swung_state.gate)
    p = obs(shared_w=1.0)
    pred = ob.predict(s, DEFAULT)
    y_pred = np.asarray(pred.x[:, 0] + pred.x[:, 2], np.float64)
    for offsets, participants in (((0.3, -0.5), (0, 1)), ((2.0, -0.5), (1,))):
        z = jnp.asarray(y_pred + np.array(offsets), jnp.float32)
        own = ob.update(pred, z, DEFAULT)                        # each axis on its own
        w_own = np.asarray(own.x[:, 3], np.float64)
        inv = 1.0 / np.asarray(own.P[:, 3, 3], np.float64)
        idx = list(participants)
        expect = (w_own[idx] * inv[idx]).sum() / inv[idx].sum()
        got = step_j(s, z, p)
        np.testing.assert_allclose(np.asarray(got.x[:, 3], np.float64), [expect, expect], rtol=1e-6)
        assert abs(expect - w_mean) > 1e-5                       # it did move
    # the left-out X axis: its omega gain was zeroed, so its P_ww is not reduced by this step
    assert float(got.P[0, 3, 3]) >= float(pred.P[0, 3, 3]) * (1 - 1e-6)


@pytest.mark.slow
def test_float32_gated_matches_float64_reference(run):
    # A composite signal: quiet start, swing on both axes at different frequencies, a 40 N and a
    # 30 N spike, 1 s of zeros and 0.3 s of NaN on X, a long quiet end. Each gate alone, all
    # together, and all with the flight-script Q.
    n = 4000
    rng = np.random.default_rng(9)
    t = np.arange(1, n + 1) * DT
    env = ((t > 2.0) & (t < 14.0)).astype(np.float64)
    z = np.stack([3.0 * env * np.sin(2 * np.pi * 0.55 * t), 1.5 * env * np.sin(2 * np.pi * 0.7 * t + 1.0)], axis=1)
    z = z + 0.4 + rng.normal(0.0, 0.4, (n, 2))
    z[800, 0] += 40.0
    z[900, 1] -= 30.0
    z[905, 0] += 15.0
    z[1000:1100, 0] = 0.0
    with_nan = z.copy()
    with_nan[1200:1230, 0] = np.nan
    cases = [obs(**{k: 1.0}) for k in ALL_GATES] + [obs(**ALL_GATES), obs(**ALL_GATES, **FLIGHT_Q)]
    zs = [(with_nan if p.gate_nan else z).astype(np.float32) for p in cases]
    got = run(zs, cases)
    for i, p in enumerate(cases):
        ref = ReferenceObserver(p).run(zs[i])
        xi = got["x"][i].astype(np.float64)
        assert np.isfinite(xi).all()
        err = np.abs(xi - ref).max(axis=(0, 1))
        # observed up to: 2e-4 N, 8e-4 N/s, 2.5e-6 N, 1.7e-5 rad/s
        assert err[0] < 1e-3 and err[2] < 1e-3, (i, err)
        assert err[1] < 5e-3, (i, err)
        assert err[3] < 2e-4, (i, err)


def test_switching_gates_does_not_recompile(step_j):
    s = ob.init(DEFAULT)
    z = jnp.asarray([0.3, -0.2], jnp.float32)
    step_j(s, z, DEFAULT)
    compiled = step_j._cache_size()
    step_j(s, z, obs(**ALL_GATES, f_hold_n=0.3, nis_max=2.0, en_tau_s=2.0))
    step_j(s, z, obs(gate_amp=1.0, shared_w=1.0))
    assert step_j._cache_size() == compiled
