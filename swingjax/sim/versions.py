"""Do the installed mujoco and mujoco-mjx belong together? Checked without importing either.

MJX reads MuJoCo's model arrays by name, so a mujoco of another minor release breaks it deep
inside a trace (mujoco 4.1 removed `geom_solmix`, which MJX 3.17 reads). `check` turns that into
one line before anything is traced; the simulator's import calls it, cli.main prints it.
"""

from importlib import metadata

# The command that puts back the locked versions (README "Install").
FIX = "pip install -r requirements/py311.txt -e .  (py312.txt on Python 3.12)"


class VersionMismatch(ImportError):
    """mujoco and mujoco-mjx are missing, of different minor releases, or do not import."""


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
