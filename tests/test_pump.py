"""The pump-then-release scenario: the swing is pumped to the asked amplitude, then left alone."""

import jax
import numpy as np
import pytest

from swingjax.sim.params import DT_CTRL, SimParams, with_values

DURATION_S = 20.0


def _config(**extra):
    return with_values(SimParams(), {
        "scenario.path": 2.0, "scenario.kick_force_n": 0.0, "scenario.duration_s": DURATION_S,
        "scenario.release_amp_m": 0.5, "payload.cable_length_m": 0.95,
        "sensors.vibration_rms_m_s2": 0.0, **extra})


@pytest.fixture(scope="module")
def runs(compiled_rollout):
    """Pumped by the vehicle, and by a 2 N push on the payload (the session's compiled rollout)."""
    configs = [_config(), _config(**{"scenario.pump_force_n": 2.0})]
    out = compiled_rollout(configs, jax.random.PRNGKey(0), DURATION_S)
    return [{k: v[i] for k, v in out.items()} for i in range(len(configs))]


@pytest.fixture
def pumped(runs):
    return runs[0]


@pytest.mark.slow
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
    held = t >= release + 1.5 * DT_CTRL
    target = pumped["target_ned"][held, :2]
    assert np.ptp(target, axis=0).max() == 0.0
    # The target held is where the vehicle was when the pilot let go.
    k = np.argmax(held)
    assert np.allclose(target[0], pumped["vehicle_ned"][k - 2, :2], atol=0.05)
    # Left alone, the passive swing decays.
    late = t >= DURATION_S - 3.0
    assert np.abs(dx[late]).max() < 0.8 * np.abs(dx[first]).max()


@pytest.mark.slow
def test_pump_by_force_keeps_the_vehicle_home_and_releases_at_the_offset(runs):
    tr = runs[1]
    t, release = tr["t_s"], tr["release_s"][-1]
    assert np.isfinite(release) and release < 8.0
    dx = tr["payload_ned"][:, 0] - tr["vehicle_ned"][:, 0]
    # Released once the swing's energy reaches 0.5 m: the swing peaks there, within the push
    # still under way in the last tick and the vehicle's share of the relative motion.
    first = (t >= release) & (t < release + 1.5)
    assert 0.45 <= np.abs(dx[first]).max() <= 0.6
    # The vehicle is not driven: its target stays home and it moves a few cm under the swing.
    assert np.abs(tr["target_ned"][:, :2]).max() == 0.0
    assert np.abs(tr["vehicle_ned"][t < release, 0]).max() < 0.15
