"""The MJX plant against classic MuJoCo on the same MJCF and the same controls."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from swingjax.sim import flight, plant
from swingjax.sim.params import DT, GRAVITY_M_S2, SimParams

STEPS = 800  # 2 s at 400 Hz


def _controls(t):
    """Open-loop rotor thrusts: hover plus a slow roll/pitch wobble, so the swing is excited."""
    base = 4.4
    wob = 0.05 * np.sin(2 * np.pi * 1.3 * t)
    return np.array([base - wob, base + wob, base + 0.5 * wob, base - 0.5 * wob])


@pytest.fixture(scope="module")
def both():
    p = SimParams()
    m = plant.classic_model(p.airframe, p.payload)
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(plant.initial_qpos(1.0))
    d.act[:] = 4.4
    ctrl = np.stack([_controls(k * DT) for k in range(STEPS)])
    classic = np.zeros((STEPS, m.nq))
    accel = np.zeros((STEPS, 3))
    for k in range(STEPS):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
        classic[k] = d.qpos
        accel[k] = d.sensordata[:3]

    mx = plant.apply(plant.base_model(), p.airframe, p.payload)
    dx = jax.jit(lambda: plant.forward(mx, mujoco.mjx.make_data(mx).replace(
        qpos=plant.initial_qpos(1.0), act=jnp.full(4, 4.4))))()

    @jax.jit
    def run(dx, ctrl):
        def body(d, c):
            d = plant.step(mx, d.replace(ctrl=c))
            return d, (d.qpos, d.sensordata[:3])
        return jax.lax.scan(body, dx, ctrl)[1]

    q, a = run(dx, jnp.asarray(ctrl, jnp.float32))
    return classic, np.asarray(q), accel, np.asarray(a)


@pytest.mark.slow
def test_mjx_matches_classic_mujoco_over_2s(both):
    classic, mjx_q, _, _ = both
    # float32 MJX against float64 MuJoCo: positions agree to < 1 mm, orientations to < 1e-3.
    assert np.max(np.abs(classic[:, :3] - mjx_q[:, :3])) < 1e-3
    assert np.max(np.abs(classic[:, 3:] - mjx_q[:, 3:])) < 1e-3
    # and the payload did swing (the comparison is not of two resting bodies)
    assert np.max(np.abs(classic[:, 8:11])) > 1e-3


@pytest.mark.slow
def test_mjx_accelerometer_matches_classic(both):
    """plant.forward restores the accelerometer that mjx 3.17 skips without constraints."""
    _, _, acc_classic, acc_mjx = both
    assert np.max(np.abs(acc_classic[:, 2])) > 5.0  # reads thrust, not free fall
    # the MJX reading is one step behind (sensors of the pass before integration, as classic)
    assert np.max(np.abs(acc_classic - acc_mjx)) < 2e-2


def test_hover_throttle_balances_weight():
    p = SimParams()
    u = flight.hover_throttle(p.airframe, p.payload, p.flight)
    thrust = 4 * plant.rotor_thrust_n(flight.thrust_to_actuator(u, p.flight), p.airframe, p.flight)
    weight = (p.airframe.mass_kg + p.payload.mass_kg) * GRAVITY_M_S2
    assert abs(float(thrust) - weight) < 1e-3 * weight
    assert 0.25 < float(u) < 0.45  # next to ArduPilot's MOT_THST_HOVER default 0.35
