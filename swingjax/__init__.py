"""swingjax: batched MuJoCo-MJX studies of an EKF payload-swing damper for ArduPilot multirotors."""

import contextlib
import io

__version__ = "0.1.0"

# mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent
# (always, on CPU). Import it once here, quietly, so `--json` output stays machine-readable.
with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx  # noqa: F401
