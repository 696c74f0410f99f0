"""mujoco.mjx, imported once, quietly, and only with a mujoco it belongs to (sim/versions.py).

mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend (warp-lang,
not in the lock files) is absent; importing it here keeps `--json` output machine-readable, and
importing it only where the simulator needs it keeps `import swingjax.<readers>` free of MuJoCo
and JAX. IMPL names MJX's implementation; "warp" (versions.IMPLS) runs where a caller passes it.
"""

import contextlib
import io

from swingjax.sim import versions

# Named, never MJX's default: a release that changes its default ("jax", "warp" and "cpp" in
# 4.2) must not change results silently. The one default of every caller (plant.base_model,
# rollout.simulate, the sweep's chunk function, bench); "warp" only where a caller passes it.
IMPL = versions.DEFAULT_IMPL

versions.check()
try:
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
        from mujoco.mjx import warp as _mjx_warp
except (ImportError, AttributeError) as err:
    raise versions.VersionMismatch(f"mujoco.mjx does not import ({type(err).__name__}: {err}); "
                                   f"fix the install with: {versions.FIX}") from err
if _mjx_warp.WARP_INSTALLED:
    # Warp logs its banner and every kernel module it loads at INFO, on stdout: keep `--json`
    # output machine-readable (its warnings and errors still show).
    _mjx_warp.warp.config.log_level = _mjx_warp.warp.LOG_WARNING
