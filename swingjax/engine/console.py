"""The checks the commands of engine/, study/, flightdata/ and vehicle/ share (no JAX at import):
outputs writable before any compute, the seed's range, MJX's implementation, the --yes size gate, the Ctrl-C line of a
sweep, a sweep folder's provenance, the mode flags. The screen contract itself is swingjax/console.py.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

from swingjax.console import BadInput, Interrupted, dumps, echo, fail, note, say  # noqa: F401  (re-exported)
from swingjax.files import OutputError, check_writable


def check_out(path: Optional[Path], force: bool, what: str, suffix: Optional[str] = None,
              folder: bool = False) -> None:
    """Refuse an output that cannot be written, or exists without --force, before any compute."""
    if path is None:
        return
    try:
        check_writable(path, what, force=force, folder=folder, suffix=suffix)
    except OutputError as e:
        fail(str(e))


SEED_MAX = 2 ** 32 - 1   # the seed of a rollout is a uint32 (sweep.py, jax.random.PRNGKey)


def check_seed(seed: int) -> None:
    if not 0 <= seed <= SEED_MAX:
        fail(f"--seed {seed}: must be an integer from 0 to {SEED_MAX}")


def check_impl(impl: str) -> None:
    """Refuse an --impl this swingjax does not run (exit 2) or whose package is missing (exit 1:
    an install to mend), before any compile; stdlib only, so before any JAX import."""
    from swingjax.sim import versions
    if impl not in versions.IMPLS:
        fail(f"--impl {impl!r}: expected one of {', '.join(versions.IMPLS)}")
    versions.require(impl)


def confirm_size(n_rollouts: int, duration_s: float, yes: bool) -> None:
    """Refuse a run estimated at over spec.CONFIRM_ABOVE_S unless --yes; say how long it would take."""
    from swingjax.engine import spec
    import jax  # the arguments are checked; the estimate needs the device kind
    devices = jax.local_devices()
    platform = devices[0].platform
    seconds = spec.estimate_s(n_rollouts, duration_s, platform) / len(devices)
    if seconds > spec.CONFIRM_ABOVE_S and not yes:
        fail(f"{n_rollouts} rollouts of {duration_s:g} s take about {spec.duration_text(seconds)} on "
             f"{len(devices)} {platform} device(s) (estimated at {spec.STEPS_PER_S['cpu' if platform == 'cpu' else 'gpu']:.2g} "
             f"rollout-steps/s each, compile excluded), more than the {spec.duration_text(spec.CONFIRM_ABOVE_S)} "
             f"a run may take without --yes; pass --yes to run it")
    if seconds > 60:
        say(f"estimated run time: about {spec.duration_text(seconds)} on {len(devices)} {platform} "
            f"device(s), compile excluded")


def interrupted(folder: Path) -> None:
    """Ctrl-C in a sweep: say what is kept and how to finish (exit 130)."""
    from swingjax.engine import store
    kept = len(store.done_chunks(folder))
    raise Interrupted(f"swingjax: interrupted; {kept} finished chunks kept in {folder / store.TABLE}; "
                      f"rerun with --resume to finish")


def verified_runs(sweep_dir: Path, force: bool):
    """(the runs table, provenance problems) of a sweep folder; a problem is refused unless --force,
    which says each one and writes it into every output."""
    from swingjax.engine import store
    from swingjax.engine.spec import SweepError
    try:
        df, problems = store.load_verified(sweep_dir)
    except SweepError as e:
        fail(str(e))
    if problems and not force:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        fail(f"{problems[0]}{more}; pass --force to use these runs anyway (the warning goes into every output)")
    for p in problems:
        say(f"swingjax: warning: {p}")
    return df, problems


def modes(**flags) -> list:
    """(mode, choice, flag text) of the mode flags given (grid.MODES' words; None = not given)."""
    return [(mode, v, f"--{mode.replace('_', '-')} {v}") for mode, v in flags.items() if v is not None]
