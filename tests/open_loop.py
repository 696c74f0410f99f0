"""One vehicle stepped by rollout._physics_step alone (no observer, no scenario), for tests of the
flight stack's response to a correction: a nearly massless payload, a clean IMU, no kick."""

import jax
import jax.numpy as jnp

from swingjax.sim import flight, frames, plant, rollout, sensors
from swingjax.sim.params import PHYSICS_HZ, SimParams, replace, with_values


def quiet_params(**flight_changes) -> SimParams:
    p = with_values(SimParams(), {"payload.mass_kg": 0.002, "sensors.vibration_rms_m_s2": 0.0,
                                       "scenario.kick_force_n": 0.0})
    return replace(p, flight=replace(p.flight, **flight_changes))


def start(p: SimParams):
    """(model, hover throttle, the 400 Hz carry at hover, the position target held there)."""
    model = plant.apply(plant.base_model(), p.airframe, p.payload)
    hover = flight.hover_throttle(p.airframe, p.payload, p.flight)
    d0 = rollout._initial_data(model, p, hover)
    key = jax.random.PRNGKey(0)
    imu0 = sensors.imu_init(key, frames.flu_to_frd(d0.sensordata[plant.SENSOR_ACCEL]), jnp.zeros(3),
                            p.sensors, PHYSICS_HZ)
    target = frames.nwu_to_ned(d0.qpos[0:3])
    return model, hover, (d0, flight.init(target), imu0, rollout.nav_init(d0), jnp.zeros((), jnp.int32), key), target
