"""The attitude target's and the vehicle's response to the damper's correction where the authors' fork
applies it, and where the other modes do."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.analysis import evaluate
from swingjax.sim import flight, frames, rollout
from swingjax.sim.params import DT, PHYSICS_HZ, SUBSTEPS, SimParams, replace

import open_loop



@pytest.fixture(scope="module")
def target_pitch():
    """Pitch of the attitude target after 3 s of a constant correction, the vehicle held level
    at its position target (so the position loop asks for no lean)."""
    p = SimParams().flight
    level = flight.Measurement(pos_ned=jnp.zeros(3), vel_ned=jnp.zeros(3), quat=frames.quat_from_euler(0.0, 0.0, 0.0),
                               gyro_frd=jnp.zeros(3), accel_frd=jnp.array([0.0, 0.0, -9.80665]))

    def run(dtheta, mode, input_tc):
        fp = replace(p, input_tc_s=input_tc)
        c = flight.Command(pos_target_ned=jnp.zeros(3), yaw_target_rad=jnp.zeros(()),
                           corr_euler=jnp.stack([0.0, dtheta]), corr_mode=mode, accel_offset_ne=jnp.zeros(2))
        body = lambda s, _: (flight.step(s, level, c, fp, 0.35, DT)[0], None)
        s, _ = jax.lax.scan(body, flight.init(jnp.zeros(3)), None, length=1200)
        return frames.quat_to_euler(s.att_target)[1]
    return jax.jit(jax.vmap(run))


def test_the_forks_per_loop_correction_is_held_at_input_tc_times_the_loop_rate(target_pitch):
    # The fork multiplies the correction into the attitude target every loop, before the input
    # shaping pulls the target back towards the (zero) demand at rate error / ATC_INPUT_TC: the
    # two balance at error = correction x ATC_INPUT_TC / dt (evaluate.lean_feedback_gain).
    d = 1e-4
    tcs = np.array([0.15, 0.3], np.float32)
    got = np.asarray(target_pitch(jnp.full(2, d), jnp.full(2, flight.CORR_FORK), jnp.asarray(tcs)))
    np.testing.assert_allclose(got, d * tcs / DT, rtol=0.02)
    # Added before the shaping ("desired"), the same correction is held at its own size.
    got = np.asarray(target_pitch(jnp.full(1, d), jnp.full(1, flight.CORR_DESIRED), jnp.asarray(tcs[:1])))
    np.testing.assert_allclose(got, d, rtol=0.02)


@pytest.fixture(scope="module")
def settled_lean():
    """Pitch of the MJX vehicle under a constant correction, averaged over the last second of 4 s,
    its position loop open (gains 0: the demand stays level while the vehicle drifts a few cm),
    payload nearly massless, clean IMU, no kick."""
    n = 4 * PHYSICS_HZ

    def one(dtheta, mode, input_tc, ang_p):
        p = open_loop.quiet_params(input_tc_s=input_tc, ang_p=ang_p, pos_p=0.0, vel_p=0.0, vel_i=0.0, vel_d=0.0)
        model, hover, carry0, target = open_loop.start(p)
        c = flight.Command(pos_target_ned=target, yaw_target_rad=jnp.zeros(()), corr_euler=jnp.stack([0.0, dtheta]),
                           corr_mode=mode, accel_offset_ne=jnp.zeros(2))

        def body(carry, k):
            carry, _ = rollout._physics_step(carry, k % SUBSTEPS, model, p, c, hover)
            pitch = frames.quat_to_euler(frames.quat_mujoco_to_ardupilot(carry[0].qpos[3:7]))[1]
            return carry, pitch
        return jnp.mean(jax.lax.scan(body, carry0, jnp.arange(n))[1][-PHYSICS_HZ:])
    return jax.jit(jax.vmap(one))


@pytest.mark.slow
def test_the_vehicle_settles_at_input_tc_minus_one_over_angle_p_times_the_loop_rate(settled_lean):
    # The target is held TC/dt times the correction ahead, but the shaper's rate feed-forward
    # (-correction/dt) must be cancelled by the angle P at rest: the vehicle sits 1/(P dt) behind
    # the target, at (TC - 1/P)/dt times the correction: -29 at the defaults (a lean against the
    # correction), +20 at ATC_ANG_P 10, +31 at ATC_INPUT_TC 0.3 (evaluate.fork_amplification).
    d = 5e-4
    fork, desired, shaped = flight.CORR_FORK, flight.CORR_DESIRED, flight.CORR_SHAPED
    cases = [(fork, 0.15, 4.5), (fork, 0.15, 10.0), (fork, 0.3, 4.5), (desired, 0.15, 4.5), (shaped, 0.15, 4.5)]
    mode, tc, ang_p = (jnp.asarray(v, jnp.float32) for v in zip(*cases))
    got = np.asarray(settled_lean(jnp.full(len(cases), d), mode, tc, ang_p)) / d
    want = [(t - 1.0 / a) * 400.0 for _, t, a in cases[:3]]
    np.testing.assert_allclose(got[:3], want, rtol=0.05)
    np.testing.assert_allclose(got[:3], [float(evaluate.fork_amplification(replace(
        SimParams().flight, input_tc_s=t, ang_p=a))) for _, t, a in cases[:3]], rtol=0.05)
    # Held once (before the shaping, or after it like the fork header's non-accumulating
    # set_correction_euler), the correction moves the vehicle by its own size.
    np.testing.assert_allclose(got[3:], 1.0, rtol=0.05)


@pytest.mark.slow
def test_at_the_swing_frequency_the_forks_path_leads_unlike_its_settled_factor():
    # The settled factor is a static figure: a 0.5 Hz sine correction reaches the MJX vehicle's
    # pitch through the fork's path with another gain and a lead (38x, +70 deg at the defaults,
    # position loop open), where the correction held before the shaping lags (1.15x, -31 deg).
    f_hz, n = 0.5, 12 * PHYSICS_HZ

    def one(mode):
        p = open_loop.quiet_params(pos_p=0.0, vel_p=0.0, vel_i=0.0, vel_d=0.0)
        model, hover, carry0, target = open_loop.start(p)

        def body(carry, k):
            corr = 2e-4 * jnp.sin(2.0 * jnp.pi * f_hz * k * DT)
            c = flight.Command(pos_target_ned=target, yaw_target_rad=jnp.zeros(()), corr_euler=jnp.stack([0.0, corr]),
                               corr_mode=mode, accel_offset_ne=jnp.zeros(2))
            carry, _ = rollout._physics_step(carry, k % SUBSTEPS, model, p, c, hover)
            return carry, frames.quat_to_euler(frames.quat_mujoco_to_ardupilot(carry[0].qpos[3:7]))[1]
        return jax.lax.scan(body, carry0, jnp.arange(n))[1]
    pitch = np.asarray(jax.jit(jax.vmap(one))(jnp.asarray([flight.CORR_FORK, flight.CORR_DESIRED])))
    t = np.arange(n) * DT
    m = t > 4.0
    z = lambda x: np.mean(x[..., m] * np.exp(-2j * np.pi * f_hz * t[m]), axis=-1)
    h = z(pitch) / z(2e-4 * np.sin(2.0 * np.pi * f_hz * t))
    fork, desired = h
    static = float(evaluate.fork_amplification(SimParams().flight))
    assert 25.0 < abs(fork) < 50.0 and 45.0 < np.degrees(np.angle(fork)) < 100.0, (abs(fork), np.angle(fork, deg=True))
    assert abs(abs(fork) / abs(static) - 1.0) > 0.15          # not the settled -28.9
    assert 0.9 < abs(desired) < 1.4 and -50.0 < np.degrees(np.angle(desired)) < -15.0
