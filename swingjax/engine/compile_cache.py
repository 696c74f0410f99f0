"""JAX's persistent compilation cache for the command line: a compiled rollout is kept on disk, so
the next `simulate` or `sweep` of the same shape (other values, same duration and swept names)
loads it in seconds instead of compiling again (15-60 s on a CPU).

Where: $SWINGJAX_COMPILE_CACHE if it names a folder, else $XDG_CACHE_HOME/swingjax/jax (default
~/.cache/swingjax/jax). SWINGJAX_COMPILE_CACHE=off (or 0, no, false) switches it off; a
JAX_COMPILATION_CACHE_DIR the user already set wins. Configured through JAX's own environment
variables, so nothing here imports JAX: they are read when JAX is first imported.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "SWINGJAX_COMPILE_CACHE"
OFF = {"off", "0", "no", "false"}
# JAX keeps entries forever unless told; 2 GB holds a few hundred compiled rollouts (~0.6 MB each
# on a CPU) and is then trimmed, least recently used first.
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
