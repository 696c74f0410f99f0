"""flight.nav_delay_s: the position loop reads the position and velocity of delay_s ago."""

import jax.numpy as jnp
import numpy as np

from swingjax.sim import rollout
from swingjax.sim.params import PHYSICS_HZ


def _read_back(delay_s, steps=200):
    start = jnp.full(6, -1.0)
    nav = jnp.tile(start, (rollout.NAV_SLOTS, 1))
    seen = []
    for k in range(steps):
        nav, got = rollout.nav_step(nav, jnp.full(6, float(k)), jnp.int32(k), delay_s)
        seen.append(float(got[0]))
    return np.array(seen)


def test_no_delay_reads_the_present():
    np.testing.assert_array_equal(_read_back(0.0), np.arange(200.0))


def test_a_delay_reads_the_past_and_the_start_before_it():
    lag = round(0.05 * PHYSICS_HZ)   # 20 physics steps
    seen = _read_back(0.05)
    np.testing.assert_array_equal(seen[lag:], np.arange(200.0 - lag))
    assert (seen[:lag] == -1.0).all()   # the ring starts full of the initial state


def test_the_longest_delay_fits_the_ring():
    lag = round(rollout.NAV_DELAY_MAX_S * PHYSICS_HZ)
    seen = _read_back(rollout.NAV_DELAY_MAX_S, steps=lag + 10)
    np.testing.assert_array_equal(seen[lag:], np.arange(10.0))
