"""mujoco.mjx, imported once and quietly.

mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent
(always, on CPU); importing it here keeps `--json` output machine-readable, and importing it
only where the simulator needs it keeps `import swingjax.<readers>` free of MuJoCo and JAX.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401
