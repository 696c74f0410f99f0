import os
import shutil
import sys
import tempfile
from pathlib import Path

# Tests run on CPU (CI has no GPU); keep XLA from grabbing every core for one small batch.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Command-line tests in subprocesses share one compile cache for the session, never the user's.
_CACHE = None
if "SWINGJAX_COMPILE_CACHE" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="swingjax-test-cache-")
    os.environ["SWINGJAX_COMPILE_CACHE"] = _CACHE
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pytest  # noqa: E402

# The session's one compiled closed loop: the compile is most of what a rollout test costs, so
# every test that needs whole traces shares one static configuration and reads the first
# `duration_s` of it (the loop is causal and nothing in it reads the end time, so a longer run
# starts as a shorter one does). Every SimParams leaf is batched: any value may differ per
# rollout without recompiling.
ROLLOUT_DURATION_S = 30.0   # the longest trace a sharing test reads (test_identify's zigzags)
ROLLOUT_BATCH = 8           # rollouts per call: fewer are padded, more are run in several calls


def batched_rollout():
    """A new jit(vmap(rollout.simulate)) in the session's configuration: full traces of
    ROLLOUT_DURATION_S, traced on its first call (test_offsets traces one on a patched module)."""
    import jax
    from swingjax.sim import rollout
    return jax.jit(jax.vmap(lambda p, k: rollout.simulate(p, k, duration_s=ROLLOUT_DURATION_S)))


class Rollouts:
    """compiled_rollout(configs, keys, duration_s): the traces of a list of SimParams as numpy
    arrays with a leading axis over `configs`, cut to their first `duration_s`. `keys` holds
    one PRNG key per configuration, or is one key for all of them."""

    def __init__(self, fn):
        self.fn = fn

    @classmethod
    def fresh(cls):
        """The same configuration compiled again, from the modules as they are now."""
        return cls(batched_rollout())

    @staticmethod
    def stack(configs):
        """One SimParams whose every leaf (float32) has a leading axis over `configs`."""
        import jax
        import numpy as np
        return jax.tree.map(lambda *xs: np.stack([np.asarray(x, np.float32) for x in xs]), *configs)

    def __call__(self, configs, keys, duration_s):
        import numpy as np
        from swingjax.sim import rollout
        if not 0 < duration_s <= ROLLOUT_DURATION_S:
            raise ValueError(f"duration_s {duration_s} outside the session rollout's (0, {ROLLOUT_DURATION_S}] s")
        n, ticks = len(configs), rollout.n_ticks(duration_s)
        keys = np.asarray(keys)
        keys = np.broadcast_to(keys, (n, *keys.shape)) if keys.ndim == 1 else keys
        if len(keys) != n:
            raise ValueError(f"{len(keys)} keys for {n} configurations")
        parts = []
        for i in range(0, n, ROLLOUT_BATCH):
            chunk, k = list(configs[i:i + ROLLOUT_BATCH]), keys[i:i + ROLLOUT_BATCH]
            pad = ROLLOUT_BATCH - len(chunk)
            out = self.fn(self.stack(chunk + chunk[:1] * pad), np.concatenate([k, k[:1].repeat(pad, 0)]))
            parts.append({name: np.asarray(v)[:len(chunk), :ticks] for name, v in out.items()})
        return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


@pytest.fixture(scope="session")
def compiled_rollout():
    return Rollouts.fresh()


@pytest.hookimpl(tryfirst=True)     # before `-m` deselects
def pytest_collection_modifyitems(items):
    # Whoever uses the shared rollout may pay its compile: keep it out of `pytest -m "not slow"`.
    for item in items:
        if "compiled_rollout" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)


def pytest_sessionfinish(session, exitstatus):
    if _CACHE is not None:
        shutil.rmtree(_CACHE, ignore_errors=True)
