"""A payload dropped or picked up in flight (scenario.payload_change): the plant's mass switches at
the scenario's step, the hover thrust follows the new weight, the mass estimate follows it, and
the scheduled gain stays within kc_max and its rate limit; before the change nothing differs."""

import jax
import numpy as np
import pytest

from swingjax.analysis import evaluate
from swingjax.sim import flight, plant
from swingjax.sim.params import CONTROL_HZ, DT_CTRL, ParamError, SimParams, replace, with_values

DURATION_S = 14.0
CHANGE_S = 3.0
HEAVY_KG = 0.756


def _case(**values):
    base = {"damper.kc": 0.128, "damper.kc_mode": 1.0, "flight.corr_mode": 2.0, "damper.fade_th_n": 0.3,
            "sensors.vibration_rms_m_s2": 0.0, "observer.r_meas": 1.0, "observer.q_d": 1e-3,
            "observer.q_dd": 1e-2, "scenario.control_on_s": 1.0, "scenario.payload_change_s": CHANGE_S}
    return with_values(SimParams(), {**base, **values})


CASES = [_case(), _case(**{"scenario.payload_change": 1.0}),
         _case(**{"scenario.payload_change": 2.0, "payload.mass_kg": HEAVY_KG})]
NONE, DROP, PICK = range(3)


@pytest.fixture(scope="module")
def result(compiled_rollout):
    tr = compiled_rollout(CASES, jax.random.PRNGKey(0), DURATION_S)
    figures = jax.jit(jax.vmap(lambda t, p: evaluate.payload_figures(t, p, DURATION_S)))
    return tr, jax.tree.map(np.asarray, figures(tr, compiled_rollout.stack(CASES)))


def _hover(p, mass_kg):
    return float(flight.hover_throttle(p.airframe, replace(p.payload, mass_kg=mass_kg), p.flight))


@pytest.mark.slow
def test_the_mass_switches_at_the_change_step(result):
    tr, _ = result
    k = int(round(CHANGE_S * CONTROL_HZ))  # tick k-1 ends at CHANGE_S: the last before it
    assert np.all(tr["payload_kg"][DROP, :k] == np.float32(0.378))
    assert np.all(tr["payload_kg"][DROP, k:] == np.float32(plant.PAYLOAD_NONE_KG))
    assert np.all(tr["payload_kg"][PICK, :k] == np.float32(plant.PAYLOAD_NONE_KG))
    assert np.all(tr["payload_kg"][PICK, k:] == np.float32(HEAVY_KG))
    # The plant feels it at once: released of 0.378 kg the vehicle climbs, loaded with 0.756 it sinks.
    vz = np.diff(tr["vehicle_ned"][:, :, 2], axis=1) * CONTROL_HZ  # NED: down positive
    assert np.all(np.abs(vz[:, k - 50:k - 1]) < 0.01)
    assert vz[DROP, k + 10] < -0.05 and vz[PICK, k + 10] > 0.05


@pytest.mark.slow
def test_before_the_change_nothing_differs(result):
    tr, _ = result
    k = int(round(CHANGE_S * CONTROL_HZ))
    for name, v in tr.items():
        if name != "payload_kg":
            np.testing.assert_array_equal(v[DROP, :k], v[NONE, :k], err_msg=name)


@pytest.mark.slow
def test_hover_throttle_settles_at_the_new_weight(result):
    tr, _ = result
    last = tr["throttle"][:, -200:].mean(axis=1)
    assert last[NONE] == pytest.approx(_hover(CASES[NONE], 0.378), rel=0.01)
    assert last[DROP] == pytest.approx(_hover(CASES[DROP], plant.PAYLOAD_NONE_KG), rel=0.01)
    assert last[PICK] == pytest.approx(_hover(CASES[PICK], HEAVY_KG), rel=0.01)
    # The near-massless pendulum stays integrable at 400 Hz: the empty cable of the drop keeps
    # swinging (~4 deg at the release, ~7 deg after the climb), the one waiting for the pick-up
    # hangs still (nothing kicks a payload that is not there).
    k = int(round(CHANGE_S * CONTROL_HZ))
    for name in ("vehicle_ned", "payload_ned", "euler_rad", "throttle", "accel_frd", "ekf_state"):
        assert np.all(np.isfinite(tr[name])), name
    assert np.all(tr["cable_angle_rad"][DROP, k:] < np.deg2rad(15.0))
    assert np.all(tr["cable_angle_rad"][PICK] < np.deg2rad(0.01))


@pytest.mark.slow
def test_the_estimate_follows_the_new_mass(result):
    tr, figs = result
    est = tr["mass_est_kg"][:, -1]
    assert abs(est[DROP]) < 0.1 * 0.378 and est[PICK] == pytest.approx(HEAVY_KG, rel=0.1)
    # the settling time the study reports: within 10 % of the payload's mass for good, several
    # swing periods with the default 2 s filter
    assert np.isnan(figs["mest_settle_s"][NONE])
    assert 2.0 < figs["mest_settle_s"][DROP] < 9.0 and 2.0 < figs["mest_settle_s"][PICK] < 9.0
    t = tr["t_s"][0]
    settled = t >= CHANGE_S + figs["mest_settle_s"][DROP]
    assert np.all(np.abs(tr["mass_est_kg"][DROP][settled]) <= 0.1 * 0.378)
    assert np.any(np.abs(tr["mass_est_kg"][DROP][~settled & (t > CHANGE_S)]) > 0.1 * 0.378)


@pytest.mark.slow
def test_the_scheduled_gain_stays_within_kc_max_and_its_rate(result):
    tr, figs = result
    d = CASES[NONE].damper
    kc = tr["kc"]
    assert np.all(kc <= d.kc_max) and np.all(kc >= d.kc_min)
    assert np.all(np.abs(np.diff(kc, axis=1)) <= d.kc_rate * DT_CTRL * (1 + 1e-4) + 1e-7)
    np.testing.assert_array_equal(figs["kc_peak"], kc.max(axis=1))
    # After the drop the estimate passes through light masses (targets up to kc_max) and falls
    # below mest_lift_kg, where the target is the fallback kc: the gain, which may rise only on a
    # settled estimate, never leaves the tuned mass's gain and ends at the fallback. After the
    # pick-up it ends at G* for the heavier payload.
    t = tr["t_s"][0]
    walk = (t > CHANGE_S) & (tr["mass_est_kg"][DROP] > 0.06) & (tr["mass_est_kg"][DROP] < 0.3)
    assert walk.sum() > 50
    at_change = kc[DROP][np.searchsorted(t, CHANGE_S)]
    assert kc[DROP][t > CHANGE_S].max() <= at_change + 1e-6 and at_change < 1.1 * d.kc
    assert tr["mass_est_kg"][DROP, -1] < d.mest_lift_kg and kc[DROP, -1] == pytest.approx(d.kc, rel=1e-6)
    m_q, g = CASES[PICK].observer.mass_kg, CASES[PICK].observer.g_m_s2
    assert kc[PICK, -1] == pytest.approx(d.g_target * m_q / (HEAVY_KG * g), rel=0.05)


def test_payload_change_settings_are_checked():
    with pytest.raises(ParamError, match="payload_change"):
        with_values(SimParams(), {"scenario.payload_change": 3.0})
