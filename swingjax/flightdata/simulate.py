"""Simulate real flights as they were flown: one batched rollout per episode or hover, traces back.

`validate` needs whole traces (the same figures are then computed on real and simulated
positions), so this runs a short list of configurations in one jit(vmap(rollout)) rather than
through the sweep engine, which keeps only scalar figures. Every leaf carries the batch axis:
the list is small and each configuration may differ anywhere (cable, gains, scenario).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from swingjax.sim import frames, rollout
from swingjax.sim.params import SimParams, validate

# Traces kept per rollout (the rest of rollout.simulate's trace is dropped on device).
KEEP = ("t_s", "vehicle_ned", "payload_ned", "accel_frd", "throttle", "euler_rad",
        "att_target_euler_rad", "tilt_rad", "cable_angle_rad", "release_s")


@functools.lru_cache(maxsize=4)
def _batched(duration_s: float):
    def one(params, key):
        trace = rollout.simulate(params, key, duration_s=duration_s)
        return {k: trace[k] for k in KEEP}
    return jax.jit(jax.vmap(one))


def stack(configs: list[SimParams]) -> SimParams:
    """One pytree whose every leaf has a leading axis over `configs`."""
    return jax.tree_util.tree_map(lambda *v: jnp.asarray(np.stack([np.asarray(x, np.float32) for x in v])),
                                  *configs)


def run(configs: list[SimParams], duration_s: float, seed: int = 0, keys=None) -> list[dict]:
    """Simulate each configuration for `duration_s` (static); returns numpy traces, one dict each.

    Positions come back in the MoCap's axes as well (`vehicle_mocap`, `payload_mocap`), so the
    episode figures read simulated and real records alike. `keys`: one PRNG key per configuration
    (default: `seed` split over them).
    """
    for i, c in enumerate(configs):
        validate(c, where=f"simulated configuration {i}")
    if keys is None:
        keys = jax.random.split(jax.random.PRNGKey(seed), len(configs))
    elif len(keys) != len(configs):
        raise ValueError(f"simulate.run: {len(keys)} keys for {len(configs)} configurations")
    out = _batched(float(duration_s))(stack(configs), keys)
    out = {k: np.asarray(v) for k, v in out.items()}
    traces = []
    for i in range(len(configs)):
        tr = {k: v[i] for k, v in out.items()}
        tr["vehicle_mocap"] = np.asarray(frames.ned_to_mocap(tr["vehicle_ned"]))
        tr["payload_mocap"] = np.asarray(frames.ned_to_mocap(tr["payload_ned"]))
        traces.append(tr)
    return traces
