"""The command line's file contract: output paths checked before anything is computed
(`check_writable`), standard JSON (`dumps`: no NaN or Infinity) and TOML read with one-line errors
(`read_toml`). A path wrong as given is an OutputError (or the caller's error class: exit 2); a file
the system refuses to read or write is a FileAccessError (exit 1). Writing files atomically: `write_atomic`. Imports no JAX."""

from __future__ import annotations

import os
import tempfile
import tomllib
from pathlib import Path

from swingjax.console import dumps, finite  # noqa: F401  (re-exported: the CLI's standard JSON)


class OutputError(ValueError):
    """An output path that is wrong as given (exists without --force, a file for a folder); the CLI exits 2."""


class FileAccessError(OSError):
    """The system refused to read or write a file (permission, a read-only or full disk, an I/O
    error); one line naming the file; the CLI exits 1, as README and --help promise."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable(path, flag: str, force: bool = False, folder: bool = False, suffix: str | None = None) -> None:
    """Refuse, before anything is computed, an output that could not be written or would be
    overwritten without `force`. `folder`: the output is a directory (a sweep's --out)."""
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        raise OutputError(f"{flag} {path}: expected a {suffix} file name")
    if path.exists():
        if folder and not path.is_dir():
            raise OutputError(f"{flag} {path}: is a file, not a folder")
        if not folder and path.is_dir():
            raise OutputError(f"{flag} {path}: is a folder, not a file")
        if not folder and not force:
            raise OutputError(f"{flag} {path} exists; pass --force to overwrite it")
    parent = _nearest_existing(path if folder else path.parent)
    if not parent.is_dir():
        raise OutputError(f"{flag} {path}: {parent} is a file, not a folder")
    try:  # a probe, not os.access: root passes access() where the file system still refuses
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise FileAccessError(f"{flag} {path}: cannot write in {parent} ({e.strerror or e})") from None


def read_toml(path: Path, what: str, error) -> dict:
    """A TOML file as a dict; every way it cannot be read is `error("<path>: ...")`, one line.

    `what` names the kind of file in the messages ("study file", "airframe profile")."""
    a = "an" if what[:1] in "aeiou" else "a"
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not {a} {what}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start}); {a} {what} is TOML") from None
    except OSError as e:
        raise FileAccessError(f"{path}: cannot read the {what} ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({e})") from None


def _umask() -> int:
    mask = os.umask(0)  # the only way to read it; set back at once
    os.umask(mask)
    return mask


def write_atomic(path, write) -> None:
    """Write through a temporary file in the same folder, then rename: never a half file.

    The file gets the mode a plain open() would give it (0666 less the umask), not the 0600
    of a temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
