"""ArduPilot's digital filters in JAX: the 2-pole low-pass (LowPassFilter2p) and the 1-pole alpha.

`biquad_init` then `biquad_apply` per sample, with the cutoff and sample rate of each call
(sensors: the IMU's INS_*_FILTER at 400 Hz; observer: the energy gate's band at 100 Hz);
`lowpass_alpha` is the coefficient of AC_PID's and AC_PosControl's first-order filters.
All work per channel on arrays of any shape.
"""

from __future__ import annotations

import jax.numpy as jnp

from swingjax.sim.params import pytree_dataclass


@pytree_dataclass
class Biquad:
    """State of ArduPilot's DigitalBiquadFilter (direct form II), per channel."""
    d1: jnp.ndarray
    d2: jnp.ndarray


def biquad_coefficients(cutoff_hz, sample_hz):
    """LowPassFilter2p coefficients (a 2nd-order Butterworth by bilinear transform)."""
    fr = sample_hz / cutoff_hz
    ohm = jnp.tan(jnp.pi / fr)
    c = 1.0 + 2.0 * jnp.cos(jnp.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * jnp.cos(jnp.pi / 4.0) * ohm + ohm * ohm) / c
    return b0, a1, a2


def biquad_init(x0, cutoff_hz, sample_hz) -> Biquad:
    """Start in steady state at x0 (ArduPilot resets the filter on its first sample)."""
    b0, _, _ = biquad_coefficients(cutoff_hz, sample_hz)
    d = x0 / (4.0 * b0)
    return Biquad(d1=d, d2=d)


def biquad_apply(s: Biquad, x, cutoff_hz, sample_hz):
    b0, a1, a2 = biquad_coefficients(cutoff_hz, sample_hz)
    d0 = x - s.d1 * a1 - s.d2 * a2
    y = b0 * d0 + 2.0 * b0 * s.d1 + b0 * s.d2
    return Biquad(d1=d0, d2=s.d1), y


def lowpass_alpha(cutoff_hz, dt):
    """First-order low-pass coefficient as ArduPilot's calc_lowpass_alpha_dt."""
    rc = 1.0 / (2.0 * jnp.pi * cutoff_hz)
    return dt / (dt + rc)
