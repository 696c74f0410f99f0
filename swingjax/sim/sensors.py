"""What the flight controller senses: filtered IMU specific force and gyro, and the throttle.

`imu_init`, then `imu_step` per 400 Hz sample: MuJoCo's accelerometer plus motor vibration and
the shaped noise (all levels in params.Sensors), through ArduPilot's INS_*_FILTER low-pass
(filters.py); the observer reads the filtered value, as the authors' does. `thrust_model` is
the straight line T = (K_scale u + K_offset) g the observer believes (by default the least-squares
fit of the rotors' curve over the hover band), `disturbance_force` its input.
Details: docs/models.md, "sim/sensors.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim import flight, plant
from swingjax.sim.filters import Biquad, biquad_apply, biquad_init
from swingjax.sim.params import Airframe, FlightStack, Observer, Sensors, SimParams, pytree_dataclass

THRUST_FIT_BAND = (0.2, 0.6)  # throttle range of the "load-cell" fit: around hover


@pytree_dataclass
class ImuState:
    accel: Biquad
    gyro: Biquad
    tone_phase: jnp.ndarray  # (2, 3) random phases of the two rotor tones per axis
    lowfreq: jnp.ndarray     # (3,) state of the low-pass part of the shaped noise [m/s^2]


def imu_init(key, accel0_frd, gyro0_frd, p: Sensors, sample_hz) -> ImuState:
    return ImuState(
        accel=biquad_init(accel0_frd, p.accel_filt_hz, sample_hz),
        gyro=biquad_init(gyro0_frd, p.gyro_filt_hz, sample_hz),
        tone_phase=jax.random.uniform(key, (2, 3), maxval=2.0 * jnp.pi),
        lowfreq=jnp.zeros(3))


def vibration(key, t_s, phase, p: Sensors):
    """Raw vibration acceleration (3,) at time t: two rotor tones plus white noise."""
    amp = jnp.sqrt(2.0) * p.vibration_rms_m_s2  # tone RMS = vibration_rms
    w = 2.0 * jnp.pi * p.rotor_freq_hz
    tones = amp * (jnp.sin(w * t_s + phase[0]) + 0.5 * jnp.sin(2.0 * w * t_s + phase[1]))
    return tones + p.vibration_rms_m_s2 * jax.random.normal(key, (3,))


def shaped_noise(key, t_s, phase, lowfreq, p: Sensors, sample_hz):
    """(noise (3,), next low-pass state (3,)): per-axis white, rotor tones and low-pass noise.

    The low-pass part is the stationary first-order process x' = a x + sqrt(1 - a^2) s w with
    a = exp(-2 pi f_c / sample_hz), so its RMS is s = lowfreq_*_m_s2 at any corner f_c. Its own
    key (folded from the vibration's) leaves the vibration's draws as they were.
    """
    k_white, k_low = jax.random.split(jax.random.fold_in(key, 1))
    white = jnp.stack([p.white_x_m_s2, p.white_y_m_s2, p.white_z_m_s2])
    tone = jnp.stack([p.tone_x_m_s2, p.tone_y_m_s2, p.tone_z_m_s2])
    low = jnp.stack([p.lowfreq_x_m_s2, p.lowfreq_y_m_s2, p.lowfreq_z_m_s2])
    w = 2.0 * jnp.pi * p.rotor_freq_hz
    tones = jnp.sqrt(2.0) * tone * (jnp.sin(w * t_s + phase[0]) + 0.5 * jnp.sin(2.0 * w * t_s + phase[1]))
    a = jnp.exp(-2.0 * jnp.pi * p.lowfreq_corner_hz / sample_hz)
    lowfreq = a * lowfreq + jnp.sqrt(1.0 - a * a) * low * jax.random.normal(k_low, (3,))
    return white * jax.random.normal(k_white, (3,)) + tones + lowfreq, lowfreq


def imu_step(s: ImuState, key, t_s, accel_frd, gyro_frd, p: Sensors, sample_hz):
    """One IMU sample: add vibration to the true specific force, filter both channels."""
    noise, lowfreq = shaped_noise(key, t_s, s.tone_phase, s.lowfreq, p, sample_hz)
    raw = accel_frd + vibration(key, t_s, s.tone_phase, p) + noise
    acc_state, acc = biquad_apply(s.accel, raw, p.accel_filt_hz, sample_hz)
    gyr_state, gyr = biquad_apply(s.gyro, gyro_frd, p.gyro_filt_hz, sample_hz)
    return ImuState(accel=acc_state, gyro=gyr_state, tone_phase=s.tone_phase, lowfreq=lowfreq), acc, gyr


def fit_thrust_model(airframe: Airframe, fs: FlightStack, g_m_s2):
    """Least-squares line (K_scale, K_offset) [kg] through the true total thrust over the band.

    Plays the part of the paper's static load-cell test: thrust against the throttle output u.
    """
    u = jnp.linspace(THRUST_FIT_BAND[0], THRUST_FIT_BAND[1], 41)
    actuator = flight.thrust_to_actuator(u, fs)
    thrust_kg = 4.0 * plant.rotor_thrust_n(actuator, airframe, fs) / g_m_s2
    u_mean, t_mean = jnp.mean(u), jnp.mean(thrust_kg)
    k_scale = jnp.sum((u - u_mean) * (thrust_kg - t_mean)) / jnp.sum((u - u_mean) ** 2)
    return k_scale, t_mean - k_scale * u_mean


def thrust_model(params: SimParams):
    """(K_scale, K_offset) the observer uses: explicit values, or the fit, times the mismatch."""
    o = params.observer
    fit_scale, fit_offset = fit_thrust_model(params.airframe, params.flight, o.g_m_s2)
    k_scale = jnp.where(jnp.isnan(o.k_scale_kg), fit_scale, o.k_scale_kg)
    k_offset = jnp.where(jnp.isnan(o.k_offset_kg), fit_offset, o.k_offset_kg)
    return k_scale * (1.0 + params.sensors.thrust_mismatch), k_offset


def disturbance_force(accel_frd, throttle, k_scale, k_offset, o: Observer):
    """F_dist = m_Q f_IMU - T in the body frame (FRD), eq. (total_disturbance) of the paper.

    T acts along -z (FRD), so the horizontal components are m_Q f_IMU alone: the thrust model
    enters only F_dist,z, which the observer does not use (as in the authors' code).
    """
    thrust_n = (k_scale * throttle + k_offset) * o.g_m_s2
    return o.mass_kg * accel_frd + jnp.stack([0.0, 0.0, thrust_n])
