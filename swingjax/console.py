"""The command line's screen contract, shared by every stage's commands (stdlib only: no JAX, no typer).

A stage's command function (engine/commands.py, study/commands.py, ...) refuses bad input with
`fail` (a BadInput: cli.main prints 'swingjax: error: ...' and exits 2), says what it does on stderr
(`say`, `note`), prints its answer on stdout (`echo`, standard JSON from `dumps`), and on Ctrl-C in a
sweep raises Interrupted (cli.main prints its line and exits 130). cli.py keeps the flags and the
exit codes; `leave` is how it exits (after Ctrl-C without the teardown that can crash under XLA's
threads). Belongs to no stage, so every stage may use it.
"""

from __future__ import annotations

import json
import math
import os
import sys


class BadInput(ValueError):
    """Input refused before anything is computed: one line; the CLI exits 2."""


class Interrupted(Exception):
    """Ctrl-C in a sweep, after saying what is kept; the CLI prints the line and exits 130."""


def echo(message: str = "") -> None:
    """A line of the answer, on stdout."""
    sys.stdout.write(f"{message}\n")
    sys.stdout.flush()


def say(message: str) -> None:
    """A line of progress or a note, on stderr."""
    sys.stderr.write(f"{message}\n")
    sys.stderr.flush()


def note(message: str) -> None:
    say(f"note: {message}")


def fail(message: str) -> None:
    raise BadInput(message)


def finite(value):
    """NaN and infinities as None (JSON null), recursively through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:  # numpy scalars
        return finite(value.item())
    return value


def dumps(value, **kwargs) -> str:
    """Standard JSON: non-finite numbers become null (Python's json would write NaN/Infinity)."""
    return json.dumps(finite(value), allow_nan=False, **kwargs)


def leave(code: int, hard: bool) -> None:
    """Exit with `code`; `hard` (the real command, not a test calling cli.main in-process) after
    Ctrl-C leaves without the interpreter's teardown. XLA's threads may still run a dispatched
    chunk, and a teardown under them can crash (BLAS "Bad memory unallocation"); every finished
    chunk is on disk already (written atomically)."""
    if code == 130 and hard:   # 128 + SIGINT: cli.EXIT_INTERRUPTED, the shell's code for Ctrl-C
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
