"""JAX's persistent compilation cache for the command line: the next `simulate` or `sweep` of the
same shape loads its compiled rollout from disk instead of compiling again.

Call `configure()` before JAX is imported (cli.py does); $SWINGJAX_COMPILE_CACHE names the folder
or switches it off (off, 0, no, false). Imports no JAX. Where it lives and how big: docs/engine.md.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "SWINGJAX_COMPILE_CACHE"
OFF = {"off", "0", "no", "false"}
# JAX keeps entries forever unless told: a few hundred compiled rollouts, then trimmed, least
# recently used first.
MAX_SIZE_BYTES = 2 << 30


def cache_dir(environ=None) -> Path | None:
    """The folder the cache uses under `environ` (default os.environ), None when switched off."""
    env = os.environ if environ is None else environ
    choice = env.get(ENV, "").strip()
    if choice.lower() in OFF:
        return None
    if choice:
        return Path(choice).expanduser()
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "swingjax" / "jax"


def configure(environ=None) -> Path | None:
    """Point JAX's persistent cache at cache_dir() unless switched off or set by the user already;
    call before JAX is imported. Returns the folder in use (None: off)."""
    env = os.environ if environ is None else environ
    if env.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(env["JAX_COMPILATION_CACHE_DIR"])
    folder = cache_dir(env)
    if folder is None:
        env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
        return None
    env["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    env.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(MAX_SIZE_BYTES))
    return folder
