"""The attitude target's response to the damper's correction where the authors' fork applies it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax import flight, frames
from swingjax import params as P

DT = 1.0 / 400.0


@pytest.fixture(scope="module")
def target_pitch():
    """Pitch of the attitude target after 3 s of a constant correction, the vehicle held level
    at its position target (so the position loop asks for no lean)."""
    p = P.SimParams().flight
    level = flight.Measurement(pos_ned=jnp.zeros(3), vel_ned=jnp.zeros(3), quat=frames.quat_from_euler(0.0, 0.0, 0.0),
                               gyro_frd=jnp.zeros(3), accel_frd=jnp.array([0.0, 0.0, -9.80665]))

    def run(dtheta, mode, input_tc):
        fp = P.replace(p, input_tc_s=input_tc)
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
