"""The zigzag path (scenario.step, path 1) driven tick by tick with a synthetic vehicle position,
no MuJoCo: the waypoints it jumps to, the dwell inside the arrival radius before each next jump
(reset when the vehicle leaves it), and the last vertex held after the asked reversals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.sim import scenario
from swingjax.sim.params import DT_CTRL, SimParams, with_values

DT = DT_CTRL
AMP, STEP, RADIUS, DWELL_S, START_S, ALT = 0.25, 0.125, 0.1, 0.5, 0.5, 1.0  # AMP, STEP exact in float32
DWELL_TICKS = int(round(DWELL_S / DT))


def zigzag(**values):
    return with_values(SimParams(), {
        "scenario.path": 1.0, "scenario.zigzag_amp_m": AMP, "scenario.zigzag_east_step_m": STEP,
        "scenario.arrival_radius_m": RADIUS, "scenario.zigzag_dwell_s": DWELL_S,
        "scenario.zigzag_start_s": START_S, "scenario.zigzag_reversals": 3.0, "scenario.hover_alt_m": ALT,
        **values}).scenario


@jax.jit
def _tick(state, t_s, pos_ned, sc):
    # As the rollout calls it: with the swing's relative position and velocity (the pump's inputs).
    return scenario.step(state, t_s, pos_ned, sc, DT, jnp.array([0.05, 0.0, 1.0]), jnp.array([0.1, 0.0, 0.0]), 3.0)


def fly(sc, vehicle, ticks):
    """Step the path for `ticks` ticks; vehicle(i, targets so far) gives the North-East position at
    tick i. Returns the targets (ticks, 3) and the pump forces (ticks, 3) as numpy arrays."""
    state, targets, forces = scenario.init(), [], []
    for i in range(ticks):
        ne = np.asarray(vehicle(i, targets), np.float32)
        state, target, force = _tick(state, jnp.float32(i * DT), jnp.array([ne[0], ne[1], -ALT]), sc)
        targets.append(np.asarray(target))
        forces.append(np.asarray(force))
    return np.array(targets), np.array(forces)


def follower(lag):
    """A vehicle that reaches each target `lag` ticks after it was set (at the origin before)."""
    return lambda i, targets: targets[i - lag][:2] if i >= lag else (0.0, 0.0)


def jumps(targets):
    """(tick, North-East target) of every change of target, the first tick included."""
    ne = targets[:, :2]
    at = [0] + [i for i in range(1, len(ne)) if not np.array_equal(ne[i], ne[i - 1])]
    return [(i, tuple(float(v) for v in ne[i])) for i in at]


def test_vertices_alternate_north_and_step_east_then_the_last_is_held():
    lag, ticks = 5, 600
    targets, forces = fly(zigzag(), follower(lag), ticks)
    assert np.all(targets[:, 2] == np.float32(-ALT)) and np.all(forces == 0.0)
    seen = jumps(targets)
    # vertex k (1-based): North +AMP for odd k, -AMP for even k, East (k - 1) STEP; 3 reversals
    # are 4 vertices, after the hover at the origin
    want = [(0.0, 0.0), (AMP, 0.0), (-AMP, STEP), (AMP, 2 * STEP), (-AMP, 3 * STEP)]
    np.testing.assert_allclose([ne for _, ne in seen], want, rtol=0, atol=1e-6)
    # the first jump at the first tick at or after zigzag_start_s
    assert seen[1][0] == int(round(START_S / DT))
    # each next vertex once the vehicle has been inside the radius for the dwell: it arrives
    # `lag` ticks after a jump and must be seen there for DWELL_S (one tick's rounding of the
    # float32 sum of dt)
    gaps = np.diff([i for i, _ in seen[1:]])
    assert np.all(np.abs(gaps - (lag + DWELL_TICKS - 1)) <= 1), gaps
    # the last vertex stays the target for the rest of the run, long after its dwell was met
    last = seen[-1][0]
    assert ticks - last > 4 * (lag + DWELL_TICKS)
    assert np.all(targets[last:, :2] == targets[-1, :2])


@pytest.mark.parametrize("reversals", [1.0, 6.0])
def test_the_number_of_reversals_is_the_asked_one(reversals):
    targets, _ = fly(zigzag(**{"scenario.zigzag_reversals": reversals}), follower(2), 700)
    north = np.array([ne[0] for _, ne in jumps(targets)[1:]])
    assert len(north) == reversals + 1
    assert np.sum(np.sign(north[1:]) != np.sign(north[:-1])) == reversals


def test_dwell_restarts_when_the_vehicle_leaves_the_radius():
    """Inside the radius (0.9 of it off the vertex) for part of the dwell, out (1.1 of it) for a
    while, back in: the next jump comes a full dwell after the return, not after the first
    entry; a vehicle that stays out never gets the next vertex."""
    start = int(round(START_S / DT))
    enter, leave, back = start + 3, start + 3 + DWELL_TICKS // 2, start + 3 + DWELL_TICKS // 2 + 10
    vertex1 = np.array([AMP, 0.0])

    def wobbly(i, _):
        if i < enter:
            return (0.0, 0.0)
        return vertex1 + np.array([0.0, (1.1 if leave <= i < back else 0.9) * RADIUS])

    seen = jumps(fly(zigzag(), wobbly, back + 2 * DWELL_TICKS)[0])
    assert seen[1] == (start, (AMP, 0.0))
    assert abs(seen[2][0] - (back + DWELL_TICKS - 1)) <= 1, (seen[2], back)

    def staying_in(i, targets):
        return (0.0, 0.0) if i < enter else vertex1 + np.array([0.0, 0.9 * RADIUS])

    seen = jumps(fly(zigzag(), staying_in, back + 2 * DWELL_TICKS)[0])
    assert abs(seen[2][0] - (enter + DWELL_TICKS - 1)) <= 1, (seen[2], enter)

    def outside(i, targets):
        return (0.0, 0.0) if i < enter else vertex1 + np.array([0.0, 1.1 * RADIUS])

    seen = jumps(fly(zigzag(), outside, back + 3 * DWELL_TICKS)[0])
    assert [ne for _, ne in seen] == [(0.0, 0.0), (AMP, 0.0)]


def test_hover_path_keeps_the_origin_whatever_the_vehicle_does():
    targets, forces = fly(zigzag(**{"scenario.path": 0.0}), lambda i, _: (AMP, 0.0), 200)
    np.testing.assert_array_equal(targets, np.tile(np.float32([0.0, 0.0, -ALT]), (200, 1)))
    assert np.all(forces == 0.0)
