"""The authors' earlier RLS observer (swingjax/sim/rls_observer.py): parity with an independent
numpy port of the firmware's equations, convergence, memory, the prediction's lead, the force
deadband, no recompiles; and in the closed loop, observer.kind switches the damper's input
while the default EKF path does not depend on any rls_* value."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference_rls
from swingjax.sim import frames, rls_observer
from swingjax.sim.params import DT_CTRL, Observer, SimParams, replace, with_values

N = 6000                     # samples of every synthetic signal: 60 s at the observer's 100 Hz
T = np.arange(N) * DT_CTRL
FREQ_HZ = 0.6                # the fit's frequency (OBS_DIST_FREQ default) and the signals'
W = 2.0 * np.pi * FREQ_HZ


def obs(**kw):
    return replace(Observer(), **kw)


@pytest.fixture(scope="module")
def run():
    """jit(scan of rls_observer.step) over N samples (3,): per sample theta, the force estimate
    with the given look-ahead, the fit now and the amplitude. Compiled once; p and the look-ahead
    are traced, so every test's values reuse it."""
    def one(forces, p, pred_time_s):
        def body(s, f):
            s, fit = rls_observer.step(s, f, p)
            return s, (s.theta, rls_observer.force_estimate(s, p, pred_time_s), fit, rls_observer.amplitude(s))
        return jax.lax.scan(body, rls_observer.init(p), forces)[1]
    fn = jax.jit(one)

    def call(forces, p, pred_time_s=0.0):
        return jax.tree.map(np.asarray, fn(jnp.asarray(forces, jnp.float32), p, jnp.float32(pred_time_s)))
    call.jitted = fn
    return call


def signal(amp_x=1.0, phase=0.4, offset_x=0.2, noise=0.0, z=3.7, seed=0):
    """X: a sine at FREQ_HZ plus an offset; Y: a smaller cosine; Z: about a payload's weight."""
    rng = np.random.default_rng(seed)
    f = np.stack([amp_x * np.sin(W * T + phase) + offset_x, 0.5 * np.cos(W * T) - 0.3, np.full(N, z)], axis=1)
    return f + noise * rng.standard_normal(f.shape)


@pytest.mark.parametrize("kw", [
    dict(),
    dict(rls_lambda=0.995, rls_cov_init=10.0, pred_time_s=0.1),
    dict(rls_lambda=0.99, rls_filt_cutoff_hz=20.0, pred_time_s=0.01),
    dict(rls_freq_hz=0.489, rls_force_th_n=4.0),          # off the signal's frequency; the deadband acts
])
def test_the_jax_step_matches_the_numpy_port_of_the_firmware(run, kw):
    kw = dict(kw)
    tp = kw.pop("pred_time_s", 0.0)
    p = obs(**kw)
    f = signal(noise=0.3)
    theta, force, _, _ = run(f, p, tp)
    want_theta, want_force = reference_rls.RLS(
        lam=p.rls_lambda, cov_init=p.rls_cov_init, freq_hz=p.rls_freq_hz, dt=p.dt_s, pred_time_s=tp,
        force_threshold_n=p.rls_force_th_n, filt_cutoff_hz=p.rls_filt_cutoff_hz).run(f)
    # float32 against float64 over 6000 recursive steps on forces of a few N
    np.testing.assert_allclose(theta, want_theta, atol=2e-4)
    np.testing.assert_allclose(force, want_force, atol=2e-4)
    if p.rls_force_th_n > 3.0:      # the deadband zeroed some samples and the port agrees where
        assert 0 < np.sum(np.all(force == 0.0, axis=1)) < N


def test_the_fit_converges_to_the_signals_amplitude_phase_and_offset(run):
    # F_x = R sin(wt + phi) + C = R cos(phi) sin(wt) + R sin(phi) cos(wt) + C
    R, phi, C = 1.3, 0.9, -0.4
    theta, _, fit, amp = run(signal(amp_x=R, phase=phi, offset_x=C, noise=0.3, seed=1), obs())
    last = T > 50.0
    A, B, Cx = theta[last, 0].mean(axis=0)
    np.testing.assert_allclose([A, B, Cx], [R * np.cos(phi), R * np.sin(phi), C], atol=0.05)
    np.testing.assert_allclose(amp[last, 0].mean(), R, rtol=0.05)
    # noise-free, the fit is the signal itself within a few memories (0.5 s) of the start
    _, _, fit, _ = run(signal(amp_x=R, phase=phi, offset_x=C), obs())
    np.testing.assert_allclose(fit[T > 5.0], signal(amp_x=R, phase=phi, offset_x=C)[T > 5.0], atol=2e-3)


def _memory_s(amplitude):
    """Time after the halving at 30 s until the period-averaged amplitude is 1/e of the way there."""
    per = int(round(1.0 / FREQ_HZ / DT_CTRL))
    smooth = np.convolve(amplitude, np.ones(per) / per, mode="same")
    k0 = int(30.0 / DT_CTRL) + per // 2
    return (k0 + np.argmax(smooth[k0:] < 0.5 + 0.5 * np.exp(-1.0))) * DT_CTRL - 30.0


@pytest.mark.parametrize("lam", [0.99, 0.995])
def test_the_forgetting_factor_gives_a_memory_of_dt_over_one_minus_lambda(run, lam):
    halved = signal() * 1.0
    halved[:, 0] = np.where(T < 30.0, 1.0, 0.5) * np.sin(W * T + 0.4) + 0.2
    amp = run(halved, obs(rls_lambda=lam))[3][:, 0]
    np.testing.assert_allclose(_memory_s(amp), DT_CTRL / (1.0 - lam), rtol=0.1)


def test_the_covariance_floor_lengthens_a_long_memory(run):
    # Every element of P is clamped to >= 0.001 (off-diagonals too): at lambda 0.998 the
    # steady diagonal (1 - lambda) 2 = 0.004 meets the floor, and the 5 s memory grows by > 15 %.
    halved = signal()
    halved[:, 0] = np.where(T < 30.0, 1.0, 0.5) * np.sin(W * T + 0.4) + 0.2
    amp = run(halved, obs(rls_lambda=0.998))[3][:, 0]
    assert _memory_s(amp) > 1.15 * DT_CTRL / (1.0 - 0.998)


def test_the_prediction_leads_the_fit_by_w_times_pred_time_at_unit_gain(run):
    # The fit is evaluated PRED_TIME ahead: a pure phase lead w Tp, no amplitude change (the EKF's
    # d + Tp d_dot has gain sqrt(1 + (w Tp)^2)).
    tp = 0.2
    f = signal(offset_x=0.0)
    _, ahead, fit, _ = run(f, obs(), tp)
    m = T > 10.0
    z = lambda x: np.mean(x[m] * np.exp(-1j * W * T[m]))
    h = z(ahead[:, 0]) / z(fit[:, 0])
    np.testing.assert_allclose(abs(h), 1.0, atol=1e-3)
    np.testing.assert_allclose(np.angle(h), W * tp, atol=2e-3)
    # ... and it is the signal Tp later
    np.testing.assert_allclose(ahead[m, 0], np.sin(W * (T[m] + tp) + 0.4), atol=2e-3)


def test_the_deadband_reads_all_three_axes(run):
    # |F| < FORCE_THRESHOLD zeroes the correction's force; in flight Z carries the payload's
    # weight, so a 0.2 N threshold never gates even when X and Y are still.
    quiet = signal(amp_x=0.0, offset_x=0.0)
    quiet[:, 1] = 0.0
    _, force, fit, _ = run(quiet, obs(rls_force_th_n=0.2))
    np.testing.assert_allclose(force[T > 2.0], fit[T > 2.0], atol=1e-6)
    quiet[:, 2] = 0.05
    force = run(quiet, obs(rls_force_th_n=0.2))[1]
    assert np.all(force[T > 2.0] == 0.0)


def test_new_values_do_not_recompile(run):
    for kw in (dict(rls_lambda=0.97), dict(rls_freq_hz=0.8, rls_cov_init=1.0), dict(rls_filt_cutoff_hz=10.0)):
        run(signal(), obs(**kw), 0.05)
    assert run.jitted._cache_size() == 1


def test_the_forks_euler_addition_is_the_shaped_quaternion_product_at_level_yaw():
    # The January firmware adds the correction to the roll and pitch of a copy of the shaped
    # target (set_correction_euler); flight.CORR_SHAPED left-multiplies the correction quaternion.
    # At yaw 0 they differ only at second order in the angles.
    c = np.array([0.02, -0.03])
    for roll, pitch in [(0.05, -0.08), (-0.1, 0.02)]:
        q = frames.quat_from_euler(roll, pitch, 0.0)
        product = frames.quat_to_euler(frames.quat_mul(frames.quat_from_euler(c[0], c[1], 0.0), q))
        added = np.array([roll + c[0], pitch + c[1], 0.0])
        err = np.abs(np.asarray(product) - added)
        assert err.max() < 2.0 * np.abs(c).max() * max(abs(roll), abs(pitch), np.abs(c).max())


# ---------------------------------------------------------------------------------------------
# in the closed loop (the session's shared compiled rollout, conftest.py)

ROLLOUT_S = 4.0


@pytest.fixture(scope="module")
def traces(compiled_rollout):
    base = {"scenario.control_on_s": 0.5, "scenario.kick_time_s": 0.2, "damper.kc": 0.1,
            "damper.fade_th_n": 0.0, "damper.pred_time_s": 0.05, "flight.corr_mode": 1.0}
    other_rls = {"observer.rls_lambda": 0.95, "observer.rls_freq_hz": 0.9, "observer.rls_force_th_n": 5.0,
                 "observer.rls_filt_cutoff_hz": 10.0, "observer.rls_cov_init": 1.0}
    configs = [with_values(SimParams(), base), with_values(SimParams(), {**base, **other_rls}),
               with_values(SimParams(), {**base, "observer.kind": 1.0, "observer.rls_freq_hz": 0.489,
                                         "observer.rls_force_th_n": 0.0})]
    return compiled_rollout(configs, jax.random.PRNGKey(3), ROLLOUT_S), configs


@pytest.mark.slow
def test_the_ekf_path_does_not_read_any_rls_value(traces):
    tr, _ = traces
    for key, v in tr.items():
        if key != "rls_theta":
            assert np.array_equal(v[0], v[1], equal_nan=True), key
    assert not np.array_equal(tr["rls_theta"][0], tr["rls_theta"][1])


@pytest.mark.slow
def test_with_kind_1_the_damper_reads_the_rls_prediction(traces):
    tr, configs = traces
    p = configs[2]
    o, d = p.observer, p.damper
    assert not np.array_equal(tr["corr_rad"][2], tr["corr_rad"][0])
    np.testing.assert_array_equal(tr["ekf_freq_hz"][2], np.float32(0.489))
    # the last sample of tick k is at k dt; the correction is k_c F(t + PRED_TIME) / m_Q
    ticks = np.arange(tr["t_s"].shape[1])
    ahead = 2.0 * np.pi * o.rls_freq_hz * (ticks * DT_CTRL + d.pred_time_s)
    x = np.stack([np.sin(ahead), np.cos(ahead), np.ones_like(ahead)], axis=1)
    force = np.einsum("tak,tk->ta", tr["rls_theta"][2].astype(np.float64), x)
    on = tr["control_on"][2]
    want_pitch = np.clip(-d.kc * force[:, 0] / o.mass_kg, -d.theta_max_rad, d.theta_max_rad)
    want_roll = np.clip(d.kc * force[:, 1] / o.mass_kg, -d.theta_max_rad, d.theta_max_rad)
    np.testing.assert_allclose(tr["corr_rad"][2][on, 1], want_pitch[on], atol=2e-5)
    np.testing.assert_allclose(tr["corr_rad"][2][on, 0], want_roll[on], atol=2e-5)
    assert np.all(tr["corr_rad"][2][~on] == 0.0)
    assert np.abs(tr["corr_rad"][2][on, 1]).max() > 1e-3   # a correction that was actually there
