"""The planar linear model of the lean feedback loop (swingjax/analysis/lean_loop.py): its analytic limits,
the properties the MJX studies found (one boundary G across masses, lowered by the attitude lag,
a faster mode than the swing that crosses), and its attitude response against the MJX vehicle's."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.analysis import evaluate
from swingjax.sim import flight, frames, rollout
from swingjax.analysis import lean_loop
from swingjax.sim.params import DT, GRAVITY_M_S2, PHYSICS_HZ, SUBSTEPS

import open_loop


def test_without_position_hold_the_swing_is_the_free_vehicle_pendulum():
    (f, rate), _ = lean_loop.modes(0.0, input_tc_s=1e-3, pos_p=0.0, vel_p=0.0, vel_d=0.0)
    want = float(evaluate.coupled_freq_hz(1.04, 0.05, 1.4, 0.378))
    assert abs(f / want - 1.0) < 1e-3 and abs(rate) < 1e-9, (f, want, rate)


def test_the_held_passive_swing_lies_between_the_bounds_and_decays():
    assert lean_loop.growth_1_s(0.0) < 0.0
    swing = [(f, r) for f, r in lean_loop.modes(0.0) if 0.4 < f < 0.6]
    assert len(swing) == 1
    f, rate = swing[0]
    assert float(evaluate.pendulum_freq_hz(1.09)) < f < float(evaluate.coupled_freq_hz(1.04, 0.05, 1.4, 0.378))
    # the MJX vehicle: 0.50 Hz, envelope decay 0.25 1/s (tau 4.0 s) with ArduPilot's defaults
    assert 0.15 < rate < 0.4, rate


def test_attitude_lag_lowers_the_boundary_and_the_mode_that_crosses_is_faster_than_the_swing():
    tcs = [0.05, 0.1, 0.15, 0.2]
    crit = [lean_loop.critical_gain(input_tc_s=t) for t in tcs]
    assert all(a > b for a, b in zip(crit, crit[1:])), crit
    for t, gc in zip(tcs, crit):
        assert lean_loop.growing_mode_hz(1.001 * gc, input_tc_s=t) > 1.3 * 0.50


@pytest.mark.parametrize("tc", [0.1, 0.15, 0.2])
def test_the_boundary_is_one_g_for_every_payload_mass(tc):
    masses = np.array([0.134, 0.25, 0.378, 0.471])
    crit = np.array([lean_loop.critical_gain(input_tc_s=tc, m_payload_kg=m) for m in masses])
    assert crit.max() / crit.min() < 1.15, crit
    kc = crit * 1.4 / (masses * GRAVITY_M_S2)  # ... reached at k_c that differ ~3x
    assert kc.max() / kc.min() > 2.5


@pytest.fixture(scope="module")
def mjx_pitch_response():
    """Gain and phase of the MJX vehicle's pitch against its commanded pitch (the position loop's
    lean plus a sine correction added before the input shaping), payload nearly massless."""
    f_hz, dur = 0.75, 12.0
    n = int(dur * PHYSICS_HZ)

    def one(input_tc):
        p = open_loop.quiet_params(input_tc_s=input_tc)
        model, hover, carry0, target = open_loop.start(p)

        def body(carry, k):
            corr = 0.02 * jnp.sin(2.0 * jnp.pi * f_hz * k * DT)
            c = flight.Command(pos_target_ned=target, yaw_target_rad=jnp.zeros(()), corr_euler=jnp.stack([0.0, corr]),
                               corr_mode=jnp.asarray(flight.CORR_DESIRED), accel_offset_ne=jnp.zeros(2))
            carry, _ = rollout._physics_step(carry, k % SUBSTEPS, model, p, c, hover)
            pitch = frames.quat_to_euler(frames.quat_mujoco_to_ardupilot(carry[0].qpos[3:7]))[1]
            return carry, (pitch, carry[1].roll_pitch_target[1] + corr)
        return jax.lax.scan(body, carry0, jnp.arange(n))[1]
    tcs = np.array([0.05, 0.15], np.float32)
    pitch, cmd = (np.asarray(v) for v in jax.jit(jax.vmap(one))(jnp.asarray(tcs)))
    t = np.arange(n) * DT
    m = t > 4.0
    z = lambda x: np.mean(x[..., m] * np.exp(-2j * np.pi * f_hz * t[m]), axis=-1)
    return f_hz, tcs, z(pitch) / z(cmd)


@pytest.mark.slow
def test_the_mjx_vehicle_follows_its_lean_command_like_the_models_input_shaping(mjx_pitch_response):
    # TC^2 l'' + TC l' + l = l_cmd: 55 deg of lag at 0.75 Hz for TC 0.15 s, 14 deg for 0.05 s.
    f_hz, tcs, h_mjx = mjx_pitch_response
    w = 2.0 * np.pi * f_hz
    h_model = 1.0 / (1.0 - (tcs * w) ** 2 + 1j * tcs * w)
    lag_mjx, lag_model = -np.degrees(np.angle(h_mjx)), -np.degrees(np.angle(h_model))
    np.testing.assert_allclose(lag_mjx, lag_model, atol=6.0)
    np.testing.assert_allclose(np.abs(h_mjx), np.abs(h_model), rtol=0.15)
