"""The closed loop: hover, swing frequency against the linear predictions, no recompilation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.analysis import evaluate
from swingjax.sim import observer
from swingjax.sim.params import DT_CTRL, SimParams, replace, with_values

# Every test here reads the first 20 s of the session's compiled rollout (conftest.py).
pytestmark = pytest.mark.slow

DURATION_S = 20.0


def _figures(tr, p):
    figs = evaluate.figures(tr, p, DURATION_S, window_s=15.0)
    figs.update(evaluate.energy_figures(tr, p, DURATION_S, window_s=15.0))
    return figs


FIGURES = jax.jit(jax.vmap(_figures))


def case(L=1.04, m=0.378, kick=1.2, kc=0.0, vibration=None, on=3.0, fade_th=1.0, measured=0.0, mode=0.0,
         observer=None):
    p = SimParams()
    vib = {} if vibration is None else {"sensors.vibration_rms_m_s2": vibration}
    obs = {f"observer.{k}": v for k, v in (observer or {}).items()}
    return with_values(p, {"payload.cable_length_m": L, "payload.mass_kg": m,
                             "scenario.kick_force_n": kick, "damper.kc": kc,
                             "scenario.control_on_s": on, "damper.fade_th_n": fade_th,
                             "damper.measured_force": measured, "flight.corr_mode": mode, **vib, **obs})


# An observer tuned to follow a damped swing (tracking.py: oscillator poles at 2.1 1/s).
FOLLOWING = {"r_meas": 1.0, "q_d": 1e-3, "q_dd": 1e-2}


CASES = [case(kick=0.0, vibration=0.0), case(L=1.04), case(L=0.4), case(L=1.04, m=0.2),
         case(kick=0.0),
         # k_c = 0 with the damper switched on at 3 s, and one never switched on: the same run
         case(fade_th=0.0), case(on=19.9, fade_th=0.0),
         # the damper fed the measured disturbance (no EKF), correction before shaping, and its
         # passive twin (same noise: no vibration)
         case(vibration=0.0, fade_th=0.0, mode=2.0),
         case(kc=0.1, vibration=0.0, fade_th=0.0, measured=1.0, mode=2.0),
         # the paper's k_c = 0.3 with the EKF in the loop, where the lean feedback allows it
         # (0.134 kg: G = 0.28), clean IMU, before shaping; and its passive twin
         case(m=0.134, vibration=0.0, fade_th=0.3, mode=2.0, observer=FOLLOWING),
         case(m=0.134, kc=0.3, vibration=0.0, fade_th=0.3, mode=2.0, observer=FOLLOWING)]


def run(compiled_rollout, configs, keys):
    trace = compiled_rollout(configs, keys, DURATION_S)
    return trace, jax.tree.map(np.asarray, FIGURES(trace, compiled_rollout.stack(configs)))


@pytest.fixture(scope="module")
def result(compiled_rollout):
    keys = jax.random.split(jax.random.PRNGKey(0), len(CASES))
    keys = keys.at[6].set(keys[5])  # the two k_c = 0 runs see the same noise
    return run(compiled_rollout, CASES, keys)


def test_hover_holds_position_and_altitude(result):
    """No kick, no vibration: the stack holds the hover point to well within 5 cm."""
    trace, figs = result
    veh = trace["vehicle_ned"][0]
    assert np.all(np.isfinite(veh))
    assert np.max(np.abs(veh[:, :2])) < 0.05  # 5 cm horizontally
    assert np.max(np.abs(veh[:, 2] + 1.0)) < 0.05  # 5 cm in altitude (target 1 m up)
    assert not figs["diverged"][0]


def test_hover_with_vibration_stays_close(result):
    """With the calibrated vibration the altitude loop (accel PID on the noisy IMU) wanders
    a few cm, as real vehicles do; horizontally the hold stays within 5 cm."""
    trace, _ = result
    veh = trace["vehicle_ned"][4]
    assert np.all(np.isfinite(veh))
    assert np.max(np.abs(veh[:, :2])) < 0.05
    assert np.max(np.abs(veh[:, 2] + 1.0)) < 0.15


@pytest.mark.parametrize("i", [1, 2, 3])
def test_swing_frequency_between_fixed_pivot_and_free_vehicle(result, i):
    """Position hold puts the pivot between fixed (sqrt(g/l)) and free (x sqrt(1 + m_L/m_Q))."""
    _, figs = result
    p = CASES[i]
    l_m = p.payload.cable_length_m + p.airframe.hook_below_cg_m
    fixed = np.sqrt(9.80665 / l_m) / (2 * np.pi)
    free = fixed * np.sqrt(1 + p.payload.mass_kg / p.airframe.mass_kg)
    f = figs["swing_freq_hz"][i]
    assert fixed * 0.99 < f < free * 1.01, (f, fixed, free)
    # the FFT peak is within 10 % of the mean of the two linear bounds as well
    assert abs(f - 0.5 * (fixed + free)) < 0.1 * f


def test_swing_decays_passively(result):
    _, figs = result
    tau = figs["tau_s"][1]
    assert np.isfinite(tau) and 1.0 < tau < 15.0
    assert not figs["diverged"][1]


def test_new_lengths_and_masses_do_not_recompile(result, compiled_rollout):
    before = compiled_rollout.fn._cache_size(), FIGURES._cache_size()
    keys = jax.random.split(jax.random.PRNGKey(1), len(CASES))
    other = [case(L=0.74, m=0.471), case(L=0.28), case(L=1.5, m=0.134), case(L=0.9, kc=0.3),
             case(L=0.5, vibration=1.0), case(kc=0.1, on=5.0), case(m=0.421, fade_th=0.3),
             case(kc=0.3, measured=1.0), case(L=0.6, mode=1.0), case(m=0.25, observer=FOLLOWING),
             case(kc=0.2, mode=2.0, observer={"r_meas": 4.6})]
    run(compiled_rollout, other, keys)
    assert (compiled_rollout.fn._cache_size(), FIGURES._cache_size()) == before == (1, 1)


def test_kc_zero_is_exactly_the_passive_vehicle(result):
    """The damper at k_c = 0, switched on (fade never closing), changes nothing, bit for bit."""
    trace, _ = result
    for key in ("vehicle_ned", "payload_ned", "euler_rad", "throttle", "ekf_state"):
        np.testing.assert_array_equal(trace[key][5], trace[key][6])
    assert np.all(trace["corr_rad"][5] == 0.0)
    # ... and the observer did see the swing while the damper was on
    assert np.max(np.abs(trace["ekf_force_n"][5][:, 0])) > 0.1


def test_traces_carry_observer_and_correction(result):
    trace, _ = result
    assert trace["ekf_state"].shape[-2:] == (2, 4)
    assert trace["ekf_freq_hz"].shape[-1] == 2 and trace["corr_rad"].shape[-1] == 2
    t = trace["t_s"][0]
    assert np.allclose(np.diff(t), 0.01, atol=1e-5) and abs(t[-1] - DURATION_S) < 1e-4


def test_the_loop_damps_when_fed_the_measured_disturbance(result):
    """The diagnostic path (no EKF): a follow correction from the measured body-frame force does
    shorten tau, so the flight loop can damp (params.py's estimated airframe, which these tests
    fly; results/superseded/findings.md)."""
    _, figs = result
    passive, fed = figs["tau_s"][7], figs["tau_s"][8]
    assert np.isfinite(passive) and np.isfinite(fed)
    assert fed < 0.7 * passive, (fed, passive)
    # ... and it is the vehicle's motion that takes the energy out
    assert figs["pivot_damping_1_s"][8] > figs["pivot_damping_1_s"][7]


def _body_from_ned(euler):
    """(T, 3, 3) rotations NED -> body FRD from ZYX euler angles (roll, pitch, yaw)."""
    r, p, y = euler[:, 0], euler[:, 1], euler[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    body_to_ned = np.stack([
        np.stack([cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy], -1),
        np.stack([cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy], -1),
        np.stack([-sp, sr * cp, cr * cp], -1)], -2)
    return np.swapaxes(body_to_ned, -1, -2)


def test_the_body_frame_disturbance_holds_the_vehicles_own_lean(result):
    """Newton on the payload gives the cable's pull on the vehicle, m_L (g - a_payload) (NED);
    the observer's input is that pull in the body frame, so the vehicle's own lean enters it
    (the positive feedback of evaluate.lean_feedback_gain). The world-frame pull alone misses
    it by twice as much (the rest: the IMU 2 cm above the CG, its 20 Hz filter)."""
    trace, _ = result
    i = 7  # passive, no vibration, L = 1.04 m, m_L = 0.378 kg
    dt = 0.01
    pay = trace["payload_ned"][i].astype(np.float64)
    a_pay = (pay[2:] - 2.0 * pay[1:-1] + pay[:-2]) / dt ** 2
    pull_ned = 0.378 * (np.array([0.0, 0.0, 9.80665]) - a_pay)
    pull_body = np.einsum("tij,tj->ti", _body_from_ned(trace["euler_rad"][i][1:-1].astype(np.float64)), pull_ned)
    m = trace["t_s"][i][1:-1] > 2.0
    fx = trace["f_dist_n"][i][1:-1, 0][m]
    miss_body, miss_world = np.std(fx - pull_body[m, 0]), np.std(fx - pull_ned[m, 0])
    assert miss_body < 0.15 * np.std(fx), (miss_body, np.std(fx))
    assert miss_body < 0.7 * miss_world, (miss_body, miss_world)


def test_the_papers_gain_with_the_ekf_in_the_loop_damps_a_light_payload(result):
    """The sign convention end to end: F_x > 0 -> nose-down correction -> a swing that decays
    faster than passive, at the paper's k_c = 0.3, through the EKF, on params.py's airframe (at
    0.378 kg the same k_c is G = 0.79: past that airframe's boundary, results/superseded/)."""
    _, figs = result
    passive, damped = 9, 10
    assert figs["lean_feedback_gain"][damped] < 0.3
    assert figs["tau_s"][damped] < 0.8 * figs["tau_s"][passive], (figs["tau_s"][damped], figs["tau_s"][passive])
    assert figs["drel_rms_m"][damped] < 0.85 * figs["drel_rms_m"][passive]
    assert figs["pivot_damping_1_s"][damped] > 1.3 * figs["pivot_damping_1_s"][passive]


def test_observer_runs_at_the_control_rate(result):
    """The rollout steps the observer once per CONTROL_HZ tick with Observer.dt_s: the observer
    alone on the traced F_dist reproduces the traced estimate; at another dt_s it does not."""
    trace, _ = result
    i = 1
    z = jnp.asarray(trace["f_dist_n"][i][:, :2], jnp.float32)

    @jax.jit
    def freq(o):
        def body(s, zk):
            s = observer.step(s, zk, o)
            return s, observer.freq_hz(s)
        return jax.lax.scan(body, observer.init(o), z)[1]

    o = CASES[i].observer
    assert np.allclose(np.asarray(freq(o)), trace["ekf_freq_hz"][i], rtol=1e-4, atol=1e-5)
    wrong = np.asarray(freq(replace(o, dt_s=2.0 * DT_CTRL)))
    assert np.max(np.abs(wrong - trace["ekf_freq_hz"][i])) > 0.05
