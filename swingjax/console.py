"""The command line's screen contract, shared by every stage's commands (stdlib only: no JAX, no typer).

A stage's command function (engine/commands.py, study/commands.py, ...) refuses bad input with
`fail` (a BadInput: cli.main prints 'swingjax: error: ...' and exits 2), says what it does on stderr
(`say`, `note`), prints its answer on stdout (`echo`, standard JSON from `dumps`), and on Ctrl-C in a
sweep raises Interrupted (cli.main prints its line and exits 130). cli.py keeps the flags and the
exit codes. Belongs to no stage, so every stage may use it.
"""

from __future__ import annotations

import json
import math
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
