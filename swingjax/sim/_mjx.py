"""mujoco.mjx, imported once, quietly, and only with a mujoco it belongs to (sim/versions.py).

mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent
(always, on CPU); importing it here keeps `--json` output machine-readable, and importing it
only where the simulator needs it keeps `import swingjax.<readers>` free of MuJoCo and JAX.
"""

import contextlib
import io

from swingjax.sim import versions

# Named, never MJX's default: a release that changes its default ("jax", "warp" and "cpp" in
# 4.2) must not change results silently.
IMPL = "jax"

versions.check()
try:
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
except (ImportError, AttributeError) as err:
    raise versions.VersionMismatch(f"mujoco.mjx does not import ({type(err).__name__}: {err}); "
                                   f"fix the install with: {versions.FIX}") from err
