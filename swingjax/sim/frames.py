"""The one place that converts between MuJoCo's frames and ArduPilot's, plus quaternion helpers.

MuJoCo world is "NWU": x North, y West, z Up (z-up, as MuJoCo expects gravity along -z).
MuJoCo body frame is FLU: x Forward, y Left, z Up.
ArduPilot uses NED for the earth frame and FRD for the body frame, pitch positive nose-up.

Both pairs differ by the same rotation S = diag(1, -1, -1) (a half turn about x), so a vector
maps as v' = S v and a rotation as R' = S R S; for a unit quaternion (w, x, y, z) that is
(w, x, -y, -z). All quaternions here are (w, x, y, z), Hamilton convention, body-to-earth.
"""

import jax.numpy as jnp

_S = jnp.array([1.0, -1.0, -1.0])


def nwu_to_ned(v):
    return v * _S


ned_to_nwu = nwu_to_ned  # S is its own inverse
flu_to_frd = nwu_to_ned
frd_to_flu = nwu_to_ned


def quat_mujoco_to_ardupilot(q_nwu_flu):
    """Attitude quaternion (FLU body to NWU world) -> (FRD body to NED earth)."""
    return q_nwu_flu * jnp.array([1.0, 1.0, -1.0, -1.0])


quat_ardupilot_to_mujoco = quat_mujoco_to_ardupilot


def quat_mul(a, b):
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_conj(q):
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_matrix(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_rotate(q, v):
    """Rotate vector v by q (body -> earth when q is an attitude)."""
    return quat_to_matrix(q) @ v


def quat_from_euler(roll, pitch, yaw):
    """ArduPilot's 3-2-1 (yaw, then pitch, then roll) Euler angles -> quaternion."""
    cr, sr = jnp.cos(roll / 2), jnp.sin(roll / 2)
    cp, sp = jnp.cos(pitch / 2), jnp.sin(pitch / 2)
    cy, sy = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    return jnp.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)


def quat_to_euler(q):
    """Quaternion -> (roll, pitch, yaw), 3-2-1 convention as ArduPilot's Quaternion::to_euler."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw], axis=-1)


def quat_from_rotvec(v):
    angle = jnp.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle -> 1/2 as angle -> 0; the series keeps float32 exact near zero.
    small = angle < 1e-4
    safe = jnp.where(small, 1.0, angle)
    k = jnp.where(small, 0.5 - angle * angle / 48.0, jnp.sin(half) / safe)
    return jnp.concatenate([jnp.cos(half), v * k], axis=-1)


def quat_to_rotvec(q):
    """Shortest rotation vector of q (w made non-negative first)."""
    q = jnp.where(q[..., :1] < 0, -q, q)
    vec = q[..., 1:]
    s = jnp.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * jnp.arctan2(s, q[..., :1])
    small = s < 1e-6
    k = jnp.where(small, 2.0, angle / jnp.where(small, 1.0, s))
    return vec * k


def tilt_cos(q):
    """cos of the angle between body z and earth z (cos(roll) cos(pitch))."""
    return quat_to_matrix(q)[..., 2, 2]


def ned_to_mocap(p_ned):
    """NED (..., 3) -> the OptiTrack MoCap axes of the flight records: x North, y Up, z East.

    Motive's frame is right-handed and Y-up; x = North and z = East are the paper's labels of its
    MoCap plots ("XZ (North-East) plane"), and x cross y = North x Up = East closes the frame.
    Only x and the up axis enter the swing figures' signs: flipping z flips a vehicle's z and
    its d_rel,z together. Works on numpy and JAX arrays alike (returns the input's kind).
    """
    import numpy as np  # local: the rest of this module is JAX-only

    return p_ned[..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0], dtype=p_ned.dtype)
