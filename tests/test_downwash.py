"""payload.downwash_m_s: the payload's drag relative to the rotor wake (results/passive_plateau)."""
import jax.numpy as jnp
import numpy as np

from swingjax.sim import rollout
from swingjax.sim.params import Payload, SimParams, field_meta


def test_still_air_is_the_old_quadratic_drag_bit_for_bit():
    c = 0.0024
    for v in ([0.3, -1.2, 0.05], [0.0, 0.0, 0.0], [-2.0, 0.5, -0.7]):
        v = jnp.asarray(v, jnp.float32)
        old = -c * jnp.linalg.norm(v) * v
        assert np.array_equal(np.asarray(rollout.payload_drag(v, c, 0.0)), np.asarray(old))


def test_payload_at_rest_is_pushed_down_by_c_w_squared():
    f = np.asarray(rollout.payload_drag(jnp.zeros(3), 0.0024, 6.0))
    np.testing.assert_allclose(f, [0.0, 0.0, -0.0024 * 36.0], rtol=1e-6)   # NWU: -z is down


def test_small_swing_velocity_sees_a_linear_damping_c_w():
    c, w = 0.0024, 6.0
    for v in (0.01, 0.1, 0.5):
        fx = float(rollout.payload_drag(jnp.asarray([v, 0.0, 0.0]), c, w)[0])
        exact = -c * np.sqrt(v * v + w * w) * v
        np.testing.assert_allclose(fx, exact, rtol=1e-6)
        # linear law -c w v, to second order in v / w
        assert abs(fx / (-c * w * v) - 1.0) <= 0.5 * (v / w) ** 2 + 1e-6


def test_default_is_still_air_with_unit_and_range():
    assert SimParams().payload.downwash_m_s == 0.0 == Payload().downwash_m_s
    m = field_meta("payload", "downwash_m_s")
    assert m["unit"] == "m/s" and m["lo"] == 0.0 and m["hi"] == 20.0
