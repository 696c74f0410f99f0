"""The plant: MJCF of a quad-X with a payload on a rigid massless cable, per-rollout fields, rotors.

world -> vehicle (free joint, IMU and rotor sites) -> cable (ball joint at the hook) -> payload
(a point mass at distance L). The topology is fixed, so one compile serves every rollout: `apply`
writes the swept values into the mjx.Model, `with_payload_mass` switches the payload's mass
inside the scan, `step` advances it. `rotor_thrust_n` is the rotors' true thrust. Frames: MuJoCo
world NWU, body FLU (frames.py). Why each field is set the way it is: docs/models.md, "sim/plant.py".
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from swingjax.sim._mjx import IMPL, mjx

from swingjax.sim.params import Airframe, DT, FlightStack, GRAVITY_M_S2, Payload

VEHICLE, CABLE, PAYLOAD = 1, 2, 3  # body ids, fixed by the MJCF below
CABLE_MASS_KG = 1e-5  # stands in for "massless"; MuJoCo needs a mass on a jointed body
# "No payload" (dropped, or not yet picked up): the cable end keeps the cable's stand-in mass, so
# the topology (and the compile) stays; the pendulum then carries ~1e-4 N, nothing the vehicle feels.
PAYLOAD_NONE_KG = CABLE_MASS_KG
PAYLOAD_RADIUS_M = 0.02  # sets only the payload's (tiny) rotational inertia

# ArduPilot quad-X motor order (AP_MotorsMatrix, MOTOR_FRAME_TYPE_X): angle from the nose
# (degrees, positive clockwise seen from above) and spin: +1 = CCW, -1 = CW.
MOTOR_ANGLES_DEG = (45.0, -135.0, -45.0, 135.0)
MOTOR_SPIN = (1.0, 1.0, -1.0, -1.0)


def rotor_positions_flu(arm_m, xp=jnp):
    """Rotor positions in the FLU body frame, shape (4, 3); xp = numpy for concrete values."""
    ang = xp.deg2rad(xp.array(MOTOR_ANGLES_DEG))
    # Angle is measured clockwise from the nose in FRD; in FLU "right" is -y.
    return xp.stack([arm_m * xp.cos(ang), -arm_m * xp.sin(ang), xp.zeros(4)], axis=-1)


def _rotor_gear(torque_coef_m):
    """Actuator gear: thrust along body z, plus the rotor's reaction torque about body z.

    A CCW rotor (seen from above) twists the body clockwise, i.e. about -z in FLU.
    """
    spin = jnp.array(MOTOR_SPIN)
    zeros = jnp.zeros(4)
    return jnp.stack([zeros, zeros, jnp.ones(4), zeros, zeros, -spin * torque_coef_m], axis=-1)


def mjcf(airframe: Airframe | None = None, payload: Payload | None = None) -> str:
    """MJCF text. Numbers here only seed the model; rollouts overwrite them (`apply`)."""
    a = airframe or Airframe()
    p = payload or Payload()
    rotors = rotor_positions_flu(a.arm_m, np)
    sites = "\n".join(
        f'      <site name="rotor{i}" pos="{x:.6f} {y:.6f} 0" size="0.01"/>'
        for i, (x, y, _) in enumerate(rotors))
    acts = "\n".join(
        f'    <general name="motor{i}" site="rotor{i}" dyntype="filter" dynprm="{a.motor_tau_s}"'
        f' gainprm="1" gear="0 0 1 0 0 {-MOTOR_SPIN[i] * a.rotor_torque_coef_m}"/>'
        for i in range(4))
    ip = 0.4 * p.mass_kg * PAYLOAD_RADIUS_M ** 2
    return f"""<mujoco model="swingjax-quad-slung-load">
  <compiler inertiafromgeom="false" angle="radian"/>
  <option timestep="{DT}" integrator="Euler" gravity="0 0 {-GRAVITY_M_S2}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="vehicle" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{a.mass_kg}" diaginertia="{a.ixx_kgm2} {a.iyy_kgm2} {a.izz_kgm2}"/>
      <geom type="box" size="0.12 0.12 0.03" contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      <site name="imu" pos="{a.imu_x_m} 0 {a.imu_z_m}" size="0.01"/>
{sites}
      <body name="cable" pos="0 0 {-a.hook_below_cg_m}">
        <joint name="swing" type="ball"/>
        <inertial pos="0 0 0" mass="{CABLE_MASS_KG}" diaginertia="1e-9 1e-9 1e-9"/>
        <body name="payload" pos="0 0 {-p.cable_length_m}">
          <inertial pos="0 0 0" mass="{p.mass_kg}" diaginertia="{ip} {ip} {ip}"/>
          <geom type="sphere" size="{PAYLOAD_RADIUS_M}" contype="0" conaffinity="0" rgba="0.8 0.3 0.1 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
{acts}
  </actuator>
  <sensor>
    <accelerometer name="imu_accel" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
  </sensor>
</mujoco>
"""


@functools.lru_cache(maxsize=1)
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(mjcf())


def base_model(impl: str = IMPL) -> mjx.Model:
    """The mjx.Model of MJX's implementation `impl` (sim/_mjx.py: "jax" unless a caller asks)."""
    return _base_model(impl)


@functools.lru_cache(maxsize=2)
def _base_model(impl: str) -> mjx.Model:
    # Cached across traces: build it eagerly even when first asked for inside a jit trace,
    # or the cache would keep that trace's tracers.
    with jax.ensure_compile_time_eval():
        return mjx.put_model(mj_model(), impl=impl)


def is_warp(model) -> bool:
    """The model runs MJX's Warp implementation (a static field: decided when tracing)."""
    return model.impl == mjx.Impl.WARP


def make_data(model) -> mjx.Data:
    """mjx.make_data for the model's implementation: Warp's allocates from the MjModel only."""
    if is_warp(model):
        return mjx.make_data(mj_model(), impl=mjx.Impl.WARP)
    return mjx.make_data(model)


SENSOR_ACCEL = slice(0, 3)
SENSOR_GYRO = slice(3, 6)


def apply(model, airframe: Airframe, payload: Payload):
    """Write the per-rollout fields into an mjx.Model; all values may be traced arrays."""
    a, p = airframe, payload
    mass = model.body_mass.at[VEHICLE].set(a.mass_kg)
    inertia = model.body_inertia.at[VEHICLE].set(jnp.stack([a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2]))
    model = with_payload_mass(model.tree_replace({"body_mass": mass, "body_inertia": inertia}), p.mass_kg)
    body_pos = (model.body_pos
                .at[CABLE].set(jnp.stack([0.0, 0.0, -a.hook_below_cg_m]))
                .at[PAYLOAD].set(jnp.stack([0.0, 0.0, -p.cable_length_m])))
    site_pos = model.site_pos.at[1:5].set(rotor_positions_flu(a.arm_m))
    site_pos = site_pos.at[0].set(jnp.stack([a.imu_x_m, 0.0, a.imu_z_m]))
    dynprm = model.actuator_dynprm.at[:, 0].set(a.motor_tau_s)
    gear = _rotor_gear(a.rotor_torque_coef_m)
    return model.tree_replace({
        "body_pos": body_pos,
        "site_pos": site_pos,
        "actuator_dynprm": dynprm,
        "actuator_gear": gear,
    })


def with_payload_mass(model, mass_kg, where=True):
    """The model with the payload body's mass (and its sphere inertia) set to `mass_kg` where
    `where` holds; both may be traced (a payload dropped or picked up in flight switches them
    inside the scan). Selecting, not rewriting, leaves an unswitched model bit for bit."""
    ip = 0.4 * mass_kg * PAYLOAD_RADIUS_M ** 2
    mass = jnp.where(where, model.body_mass.at[PAYLOAD].set(mass_kg), model.body_mass)
    inertia = jnp.where(where, model.body_inertia.at[PAYLOAD].set(jnp.stack([ip, ip, ip])), model.body_inertia)
    return model.tree_replace({"body_mass": mass, "body_inertia": inertia})


def thrust_curve(r, expo):
    """Thrust fraction of a rotor at normalised actuator r for a given expo: (1-e) r + e r^2."""
    return (1.0 - expo) * r + expo * r * r


def rotor_thrust_n(actuator, airframe: Airframe, fs: FlightStack):
    """True rotor thrust [N] for actuator outputs: the rotors' own curve (Airframe.true_thrust_expo)
    over the MOT_SPIN_MIN..MAX range, not ArduPilot's belief (flight.thrust_to_actuator)."""
    r = jnp.clip((actuator - fs.spin_min) / (fs.spin_max - fs.spin_min), 0.0, 1.0)
    return airframe.rotor_thrust_max_n * thrust_curve(r, airframe.true_thrust_expo)


def classic_model(airframe: Airframe, payload: Payload) -> mujoco.MjModel:
    """A classic MjModel with the same values (concrete floats), for the reference tests/bench."""
    return mujoco.MjModel.from_xml_string(mjcf(airframe, payload))


def initial_qpos(alt_m):
    """Vehicle at (0, 0, alt) level, payload hanging straight down (ball joint identity)."""
    return jnp.concatenate([jnp.stack([0.0, 0.0, alt_m]), jnp.array([1.0, 0, 0, 0, 1.0, 0, 0, 0])])


def cable_angle(d) -> jnp.ndarray:
    """Angle of the cable from the downward vertical [rad] (from the kinematics, not sensors)."""
    hook = d.xpos[CABLE]
    v = d.xpos[PAYLOAD] - hook
    return jnp.arctan2(jnp.linalg.norm(v[:2]), -v[2])


def forward(model, d):
    """mjx.forward plus the acceleration-stage sensors.

    mujoco-mjx 3.17's `forward` returns early when there are no constraints (our case: contacts
    off) and then never calls `sensor_acc`, so the accelerometer would read exactly zero.
    Warp's forward computes every sensor and has no separate `sensor_acc`.
    """
    if is_warp(model):
        return mjx.forward(model, d)
    return mjx.sensor_acc(model, mjx.forward(model, d))


def step(model, d):
    """One Euler step (what mjx.step does for this model) with a working accelerometer.
    Warp's `euler` does not exist outside its `step`, which runs forward (all sensors) first."""
    if is_warp(model):
        return mjx.step(model, d)
    return mjx.euler(model, forward(model, d))
