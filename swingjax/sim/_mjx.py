"""mujoco.mjx, imported once, quietly, and only with a mujoco it belongs to.

mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent
(always, on CPU); importing it here keeps `--json` output machine-readable, and importing it
only where the simulator needs it keeps `import swingjax.<readers>` free of MuJoCo and JAX.

MJX reads MuJoCo's model arrays by name, so a mujoco of another minor release breaks it deep
inside a trace (mujoco 4.1 removed `geom_solmix`, which MJX 3.17 reads). `check_versions` turns
that into one line before anything is compiled; cli.py calls it, and so does this import.
"""

import contextlib
import io
from importlib import metadata

# The implementation is named, never MJX's default: a release that changes its default
# ("jax", "warp", "cpp" in 4.2) must not change results silently.
IMPL = "jax"

FIX = "pip install -r requirements/lock-py311.txt && pip install --no-deps -e ."


class VersionMismatch(ImportError):
    """mujoco and mujoco-mjx are missing or of different minor releases."""


def _minor(version: str) -> tuple[int, ...]:
    return tuple(int(part) for part in version.split(".")[:2] if part.isdigit())


def check_versions() -> None:
    """Raise VersionMismatch (one line, both versions, the fix) unless mujoco and MJX belong together."""
    try:
        import mujoco
        core = mujoco.__version__
    except ImportError:
        core = None
    try:
        accelerated = metadata.version("mujoco-mjx")
    except metadata.PackageNotFoundError:
        accelerated = None
    if core is None or accelerated is None or _minor(core) != _minor(accelerated):
        raise VersionMismatch(
            f"mujoco {core or 'not installed'} and mujoco-mjx {accelerated or 'not installed'} do not belong "
            f"together (they must share a minor release); fix the install with: {FIX}")


check_versions()
try:
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
except (ImportError, AttributeError) as err:
    raise VersionMismatch(f"mujoco.mjx does not import ({type(err).__name__}: {err}); "
                          f"fix the install with: {FIX}") from err
