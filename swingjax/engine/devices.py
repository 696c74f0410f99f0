"""Which JAX device a command runs on: `--device cpu|gpu` of bench, identify and validate.

One choice for every command: JAX's devices of that kind, refused in one line naming the
backends JAX does see. Commands without `--device` (and identify or validate without it) run
on JAX's default device, the GPU where JAX has one.
"""

from __future__ import annotations

import contextlib

KINDS = ("cpu", "gpu")


class DeviceError(ValueError):
    """A device kind JAX does not see here: bad input (exit code 2)."""


def pick(kind: str) -> list:
    """JAX's devices of `kind` ("cpu", "gpu"), or DeviceError naming the backends it has."""
    import jax
    try:
        devs = jax.devices(kind)
    except RuntimeError:
        devs = []
    if not devs:
        raise DeviceError(f"--device {kind}: JAX sees no {kind.upper()} here "
                          f"(backends: {', '.join(sorted({d.platform for d in jax.devices()}))})")
    return devs


def on(kind: str | None):
    """A context in which JAX computes on the first device of `kind`; None: JAX's default."""
    if kind is None:
        return contextlib.nullcontext()
    import jax
    return jax.default_device(pick(kind)[0])
