"""The serial numpy/MuJoCo baseline against the JAX/MJX closed loop (a cross-check of both).

With every noise source off, the two are the same equations on the same MJCF: the only
difference is float32 (MJX, flight stack, EKF) against float64 (classic MuJoCo, numpy). The
closed loop is stable, so rounding does not grow: measured over 10 s through the kick, the
positions agree to ~5e-6 m, the EKF frequency to ~1e-6 Hz, the corrections to ~6e-6 rad. The
tolerances below are 20-100x those, far below anything physical (the swing is ~0.1-0.3 m, the
EKF moves by ~0.1 Hz), so a real difference in any equation (a sign, a filter, one step of
delay) fails them. The tilt is the exception: the JAX side computes arccos(cos tilt) in
float32, whose resolution near zero tilt is sqrt(2 eps_32) ~ 5e-4 rad, hence 1e-3 rad there.
"""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from swingjax.engine import baseline
from swingjax.analysis import evaluate
from swingjax.sim import rollout, sensors
from swingjax.sim.params import ParamError, Payload, SimParams, replace, with_values

DURATION_S = 10.0
CONTROL_ON_S = 3.0
WINDOW_S = DURATION_S - CONTROL_ON_S
POS_TOL_M = 1e-4
FREQ_TOL_HZ = 1e-4
ANGLE_TOL_RAD = 1e-4
TILT_TOL_RAD = 1e-3
ACCEL_W_MAX_HZ = 0.605


def case(**values):
    # Noise off; FADE_TH 0.3 N (the authors' flight script) so the correction is not faded
    # out two seconds after it starts, i.e. the damper really acts during the comparison.
    base = {"sensors.vibration_rms_m_s2": 0.0, "scenario.control_on_s": CONTROL_ON_S,
            "damper.fade_th_n": 0.3}
    return with_values(SimParams(), {**base, **values})


CASES = {
    "passive": case(),
    "shaped": case(**{"damper.kc": 0.3, "flight.corr_mode": 1.0}),
    "desired": case(**{"damper.kc": 0.3, "flight.corr_mode": 2.0}),
    # The fork's per-loop injection amplifies ~29x, against the correction (README,
    # evaluate.fork_amplification): k_c >= 0.02 flips the vehicle in
    # both implementations alike, so compare it at a gain where the loop still holds.
    "fork": case(**{"damper.kc": 0.005, "flight.corr_mode": 0.0}),
    # W_MAX just above W_INIT: the EKF (which reaches ~0.61 Hz here since the offsets are
    # shaped as AC_PosControl does; ~0.69 Hz when the accel was added directly) runs into
    # its clamp.
    "accel": case(**{"damper.kc": 0.3, "damper.inject_accel": 1.0,
                     "observer.w_max_rad_s": 2 * math.pi * ACCEL_W_MAX_HZ}),
    # The fade at work: no swing for the first 2 s closes it (FADE_DLY, FADE_OUT_T), the
    # estimated amplitude of the late kick's swing passes FADE_TH at ~3.3 s and opens it again
    # (FADE_IN_T). FADE_DLY is put between two ticks: the timer sums dt = 0.01 s, which after
    # 200 ticks is 1.9999985 in float32 but 2.0000000000000013 in float64, so at exactly 2 s
    # the two sides would start the fade one tick (10 ms) apart.
    "fade": case(**{"damper.kc": 0.3, "flight.corr_mode": 1.0, "damper.fade_th_n": 0.2,
                    "damper.fade_dly_s": 1.995, "scenario.kick_time_s": 2.5}),
}
NAMES = list(CASES)


@pytest.fixture(scope="module")
def runs(compiled_rollout):
    """Per case: the JAX trace (the keys of the sweep's outputs="metrics"), its figures, and the
    baseline's trace and figures."""
    configs = list(CASES.values())
    trace = compiled_rollout(configs, jax.random.split(jax.random.PRNGKey(0), len(CASES)), DURATION_S)
    metrics = jax.eval_shape(lambda p, k: rollout.simulate(p, k, DURATION_S, outputs="metrics"),
                             configs[0], jax.random.PRNGKey(0))
    trace = {k: trace[k] for k in metrics}
    figures = jax.jit(jax.vmap(lambda tr, p: evaluate.figures(tr, p, DURATION_S, WINDOW_S)))
    figs = jax.tree.map(np.asarray, figures(trace, compiled_rollout.stack(configs)))
    out = {}
    for i, name in enumerate(NAMES):
        ref = {k: v[i] for k, v in trace.items()}
        ref_figs = {k: v[i] for k, v in figs.items()}
        base = baseline.run(CASES[name], seed=0, duration_s=DURATION_S)
        base_figs = jax.tree.map(np.asarray, evaluate.figures(base, CASES[name], DURATION_S, WINDOW_S))
        out[name] = (ref, ref_figs, base, base_figs)
    return out


@pytest.mark.slow
def test_trace_keys_and_shapes_match_the_jax_rollout(runs):
    ref, _, base, _ = runs["passive"]
    # The hover-thrust mass estimate is not ported (it has its own parity tests, with the applet),
    # nor the pump's let-go time (the reference flies hover-kick and zigzag only).
    assert set(base) == set(ref) - {"mass_est_kg", "release_s"}
    np.testing.assert_array_equal(base["kc"], ref["kc"])
    for k in base:
        assert base[k].shape == ref[k].shape, k
    np.testing.assert_allclose(base["t_s"], ref["t_s"], atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_trajectory_agrees_with_jax(runs, name):
    ref, _, base, _ = runs[name]
    for k in ("vehicle_ned", "payload_ned"):
        np.testing.assert_allclose(base[k], ref[k], rtol=0, atol=POS_TOL_M, err_msg=k)
    np.testing.assert_allclose(base["ekf_freq_hz"], ref["ekf_freq_hz"], rtol=0, atol=FREQ_TOL_HZ)
    np.testing.assert_allclose(base["corr_rad"], ref["corr_rad"], rtol=0, atol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(base["cable_angle_rad"], ref["cable_angle_rad"], rtol=0, atol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(base["tilt_rad"], ref["tilt_rad"], rtol=0, atol=TILT_TOL_RAD)


@pytest.mark.slow
def test_the_comparison_is_not_vacuous(runs):
    """The kick swings the payload, the EKF leaves its initial 0.6 Hz, and every damper mode
    moves the vehicle well beyond the tolerance (so a wrong correction path would show)."""
    _, _, base, _ = runs["passive"]
    assert np.max(runs["accel"][2]["ekf_freq_hz"]) == pytest.approx(ACCEL_W_MAX_HZ, abs=1e-12)
    assert np.max(base["cable_angle_rad"]) > math.radians(5.0)
    assert np.max(np.abs(base["ekf_freq_hz"][:, 0] - 0.6)) > 0.05
    assert np.all(base["corr_rad"] == 0.0)
    for name in NAMES[1:]:
        other = runs[name][2]
        # (fork: a small per-loop correction, 0.003 rad at k_c = 0.005, amplified by the loop)
        assert np.max(np.abs(other["corr_rad"])) > 1e-3, name
        moved = np.max(np.abs(other["vehicle_ned"] - base["vehicle_ned"]))
        assert moved > 100 * POS_TOL_M, (name, moved)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_figures_agree_with_jax(runs, name):
    _, rf, _, bf = runs[name]
    assert bool(bf["diverged"]) == bool(rf["diverged"])
    for k in ("swing_freq_hz", "ekf_freq_hz"):
        assert abs(float(bf[k]) - float(rf[k])) < 1e-3, (k, bf[k], rf[k])
    tau_b, tau_r = float(bf["tau_s"]), float(rf["tau_s"])
    if math.isfinite(tau_r):
        assert abs(tau_b - tau_r) < 1e-2 * tau_r, (tau_b, tau_r)
    else:
        assert not math.isfinite(tau_b), tau_b
    conv_b, conv_r = float(bf["convergence_time_s"]), float(rf["convergence_time_s"])
    assert (math.isnan(conv_b) and math.isnan(conv_r)) or abs(conv_b - conv_r) <= 0.011, (conv_b, conv_r)


@pytest.mark.slow
def test_passive_figures_are_physical(runs):
    """The passive decay is measurable (finite tau) and the swing frequency lies near the
    linear bounds (fixed pivot sqrt(g/L), free vehicle), as test_rollout checks on the JAX side."""
    _, _, _, bf = runs["passive"]
    assert 1.0 < float(bf["tau_s"]) < 15.0
    assert float(bf["pendulum_freq_hz"]) * 0.95 < float(bf["swing_freq_hz"]) < float(bf["free_vehicle_freq_hz"]) * 1.01


def test_vibration_matches_the_jax_formula():
    """Same phases and the same normal draw: the tone-plus-noise sample equals sensors.vibration.

    Early times only: JAX's float32 tone phase 2 pi 170 Hz t loses ~eps_32 * 2 pi 170 t rad
    (5e-4 rad at 7 s, which on a 4.5 m/s^2 tone is the whole 1e-4 tolerance)."""
    sn = SimParams().sensors
    key = jax.random.PRNGKey(3)
    phase = np.asarray(jax.random.uniform(jax.random.PRNGKey(4), (2, 3), maxval=2 * np.pi))
    normal = np.asarray(jax.random.normal(key, (3,)))
    floats = baseline._floats(sn, "sensors")
    for t in (0.0, 0.0137, 0.3125):
        ref = np.asarray(sensors.vibration(key, t, jnp.asarray(phase), sn))
        got = baseline.vibration(t, phase.tolist(), normal.tolist(), floats)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-4)


def test_vibration_reaches_the_loop_and_seeds_repeat():
    p = with_values(SimParams(), {"scenario.kick_force_n": 0.0})
    a = baseline.run(p, seed=1, duration_s=2.0)
    b = baseline.run(p, seed=1, duration_s=2.0)
    c = baseline.run(p, seed=2, duration_s=2.0)
    quiet = baseline.run(with_values(p, {"sensors.vibration_rms_m_s2": 0.0}), seed=1, duration_s=2.0)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert np.max(np.abs(a["vehicle_ned"] - c["vehicle_ned"])) > 1e-5
    # noise on the IMU moves the altitude loop (accel PID) away from the quiet hover
    assert np.max(np.abs(a["vehicle_ned"][:, 2] - quiet["vehicle_ned"][:, 2])) > 1e-4


def test_a_diverging_run_turns_nan_and_is_flagged(monkeypatch):
    """Classic MuJoCo would reset a blown-up state silently; the baseline keeps NaN like MJX."""
    real_step = mujoco.mj_step
    calls = {"n": 0}

    def blow_up_at_step_400(m, d):
        real_step(m, d)
        calls["n"] += 1
        if calls["n"] == 400:
            d.qvel[0] = np.nan
    monkeypatch.setattr(baseline.mujoco, "mj_step", blow_up_at_step_400)
    p = with_values(SimParams(), {"sensors.vibration_rms_m_s2": 0.0})
    trace = baseline.run(p, duration_s=3.0)
    assert np.all(np.isfinite(trace["vehicle_ned"][:99]))
    assert np.all(np.isnan(trace["vehicle_ned"][-100:]))
    assert bool(evaluate.figures(trace, p, 3.0, 2.0)["diverged"])


def test_steps_per_second_counts_400hz_steps():
    r = baseline.steps_per_second(SimParams(), n_rollouts=2, duration_s=0.5)
    assert r["n_steps"] == 2 * 50 * 4
    assert r["wall_s"] > 0 and math.isclose(r["steps_per_s"], r["n_steps"] / r["wall_s"])


def test_bad_input_is_refused_with_one_line():
    batched = replace(SimParams(), payload=replace(Payload(), cable_length_m=np.array([1.0, 2.0])))
    with pytest.raises(ParamError, match="payload.cable_length_m"):
        baseline.run(batched)
    with pytest.raises(ParamError, match="payload.mass_kg"):
        baseline.run(replace(SimParams(), payload=replace(Payload(), mass_kg=-1.0)))
    with pytest.raises(ParamError, match="duration_s"):
        baseline.run(SimParams(), duration_s=-1.0)
    with pytest.raises(ParamError, match="n_rollouts"):
        baseline.steps_per_second(SimParams(), n_rollouts=0, duration_s=1.0)
