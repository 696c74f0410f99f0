"""The pump-then-release scenario: the swing is pumped to the asked amplitude, then left alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax import params as P
from swingjax import rollout

DURATION_S = 20.0


@pytest.fixture(scope="module")
def pumped():
    params = P.with_values(P.SimParams(), {
        "scenario.path": 2.0, "scenario.kick_force_n": 0.0, "scenario.duration_s": DURATION_S,
        "scenario.release_amp_m": 0.5, "payload.cable_length_m": 0.95,
        "sensors.vibration_rms_m_s2": 0.0})
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float32), params)
    run = jax.jit(lambda p: rollout.simulate(p, jax.random.PRNGKey(0), duration_s=DURATION_S))
    return {k: np.asarray(v) for k, v in run(params).items()}


def test_pump_releases_at_the_asked_amplitude_and_then_holds(pumped):
    t = pumped["t_s"]
    release = pumped["release_s"][-1]
    assert np.isfinite(release) and 2.0 < release < 12.0
    dx = pumped["payload_ned"][:, 0] - pumped["vehicle_ned"][:, 0]
    after = t >= release
    # The first half cycle after the release peaks at the asked amplitude (drag takes a little).
    first = after & (t < release + 1.0)
    assert 0.45 <= np.abs(dx[first]).max() <= 0.55
    # Before the pump starts nothing swings; after the release the target no longer moves.
    assert np.abs(dx[t < 2.0]).max() < 1e-3
    # (t_s is the end of each 100 Hz tick; the scenario saw its start.)
    held = t >= release + 1.5 * rollout.DT_CTRL
    target = pumped["target_ned"][held, :2]
    assert np.ptp(target, axis=0).max() == 0.0
    # The target held is where the vehicle was when the pilot let go.
    k = np.argmax(held)
    assert np.allclose(target[0], pumped["vehicle_ned"][k - 2, :2], atol=0.05)
    # Left alone, the passive swing decays.
    late = t >= DURATION_S - 3.0
    assert np.abs(dx[late]).max() < 0.8 * np.abs(dx[first]).max()
