"""Do the installed mujoco and mujoco-mjx belong together? Checked without importing either.

MJX reads MuJoCo's model arrays by name, so a mujoco of another minor release breaks it deep
inside a trace (mujoco 4.1 removed `geom_solmix`, which MJX 3.17 reads). `check` turns that into
one line before anything is traced; the simulator's import calls it, cli.main prints it.
"""

from importlib import metadata

# The command that puts back the locked versions (README "Install").
FIX = "pip install -r requirements/py311.txt -e .  (py312.txt on Python 3.12)"


# MJX's implementations the simulator runs, the default first. "warp" runs NVIDIA Warp kernels
# (a CUDA GPU, or the CPU) and needs warp-lang, mujoco-mjx's `warp` extra, which is not in the
# lock files (a 150 MB wheel; docs/reference.md, issue 27).
IMPLS = ("jax", "warp")
DEFAULT_IMPL = IMPLS[0]


class VersionMismatch(ImportError):
    """mujoco and mujoco-mjx are missing, of different minor releases, or do not import."""


class MissingPackage(VersionMismatch):
    """An optional package a chosen option needs is not installed: an install to mend (exit code 1)."""


def installed(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def minor(version: str) -> tuple[int, ...]:
    """(major, minor) of a release string: '4.2.0' -> (4, 2), '4.2.0rc1' -> (4, 2)."""
    parts = []
    for part in version.split(".")[:2]:
        digits = "".join(ch for ch in part if ch.isdigit()) if part[:1].isdigit() else ""
        parts.append(int(digits) if digits else -1)
    return tuple(parts)


def check(core: str | None = None, accelerated: str | None = None) -> None:
    """Raise VersionMismatch unless mujoco and mujoco-mjx share a minor release.

    The core's version is read from `mujoco-core` (mujoco >= 4, what `import mujoco` loads) or
    from `mujoco` (3.x); arguments override what is installed (tests).
    """
    core = core or installed("mujoco-core") or installed("mujoco")
    accelerated = accelerated or installed("mujoco-mjx")
    if core is None or accelerated is None or minor(core) != minor(accelerated):
        raise VersionMismatch(
            f"mujoco {core or 'not installed'} and mujoco-mjx {accelerated or 'not installed'} do not "
            f"belong together (they must share a minor release); fix the install with: {FIX}")


def warp_fix() -> str:
    """The command that adds MJX's Warp implementation to this install (warp-lang at the version
    the installed mujoco-mjx asks for)."""
    return f"pip install 'mujoco-mjx[warp]=={installed('mujoco-mjx') or '4.2.0'}'"


def require(impl: str, where: str = "--impl") -> None:
    """Raise MissingPackage unless what MJX's implementation `impl` needs is installed (checked
    without importing it: warp-lang's import prints, and takes seconds)."""
    if impl == "warp" and installed("warp-lang") is None:
        raise MissingPackage(f"{where} warp: MJX's Warp implementation needs warp-lang, which is not "
                             f"installed; install it with: {warp_fix()}")
